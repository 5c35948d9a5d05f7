"""``sensor_timeout_reaction``: FAULT with zero current within 100 ms of an injected sensor loss."""

from __future__ import annotations

from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.icd import ASSIST_FAULT, command_values
from hil.icdmap import COMMAND, STATUS, SUPERVISED
from hil.records import DIRECTION_RX, DIRECTION_TX, FrameRecord, PeriodRecord, RunEnd

IQ_ZERO_A = 0.005  # half an IqRequest step (0.01 A): "IqRequest = 0" on the wire
FAULT_CODE_WINDOW_S = 1.0  # a FaultCode this long after a loss's start is reported with it


class SensorTimeoutReaction(Gate):
    """For each injected loss of a 10 ms sensor frame: FAULT and IqRequest 0 within 100 ms.

    The losses are the scenario's drop-outs (``RunInfo.injections``) of
    ``BENCH_Wheel``, ``BENCH_Pedal`` or ``BENCH_Motor`` lasting at least
    ``min_loss_s`` (the ICD only requires a reaction to a gap of more than
    50 ms; 60 ms is that plus one frame cycle); the loss starts at the
    drop-out's ``from_s``. Reaction time = sim time of the first trusted
    ``MCU_Command`` at or after ``from_s`` with AssistState FAULT and
    ``|IqRequest| < 0.005 A``, minus ``from_s``. Decided at the first plant
    record past ``from_s + reaction_max_s``. INCONCLUSIVE for a drop-out the
    bench did not perform (it transmitted the frame inside the window) and
    for one whose deadline lies after the run's end without a reaction; a
    missing reaction is excused by a bench fault from 50 ms before the loss
    to the deadline. The first nonzero ``FaultCode`` of ``MCU_Status`` within
    1 s after the loss's start is reported. NOT_EXERCISED: no qualifying drop-out started
    during the run.
    """

    name = "sensor_timeout_reaction"
    defaults: ClassVar[dict[str, float]] = {
        "reaction_max_s": 0.100,
        "min_loss_s": 0.060,
    }
    positive = frozenset({"reaction_max_s"})
    non_negative = frozenset({"min_loss_s"})
    frames = ((DIRECTION_RX, COMMAND), (DIRECTION_RX, STATUS),
              (DIRECTION_TX, SUPERVISED))

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.sensor_frames = {m.frame_id: m.name for m in self.icd.messages(SUPERVISED)}
        self.status_id = self.icd.status.frame_id
        self.fault_code = self.icd.fault_code_signal or ""
        names = set(self.sensor_frames.values())
        self.losses: list[dict[str, Any]] = []
        self.ignored: list[dict[str, Any]] = []
        for inj in sorted(self.ctx.info.injections, key=lambda i: (i.from_s, i.message)):
            entry: dict[str, Any] = {"message": inj.message, "from_s": inj.from_s,
                                     "to_s": inj.to_s}
            if inj.message in names and inj.to_s - inj.from_s >= self.th["min_loss_s"]:
                entry.update(reaction_time_s=None, fault_command_time_s=None, fault_code=None,
                             frames_sent_during_loss=0, decided=False)
                self.losses.append(entry)
            else:
                self.ignored.append(entry)
        self.open = list(self.losses)

    def on_frame(self, rec: FrameRecord) -> None:
        t = rec.sim_time_s
        if t < 0.0:
            return
        if rec.direction == DIRECTION_RX and rec.arbitration_id == self.status_id:
            code = (rec.signals or {}).get(self.fault_code)
            if code and not rec.errors:
                for loss in self.losses:
                    if (loss["fault_code"] is None
                            and loss["from_s"] <= t <= loss["from_s"] + FAULT_CODE_WINDOW_S):
                        loss["fault_code"] = int(code)
            return
        if not self.open:
            return
        if rec.direction == DIRECTION_TX:
            name = self.sensor_frames[rec.arbitration_id]
            for loss in self.open:
                if loss["message"] == name and loss["from_s"] <= t < loss["to_s"]:
                    loss["frames_sent_during_loss"] += 1
        else:
            v = command_values(self.icd, rec)
            if v is None or v[0] != ASSIST_FAULT or abs(v[1]) >= IQ_ZERO_A:
                return
            for loss in self.open:
                if loss["from_s"] <= t and loss["reaction_time_s"] is None:
                    loss["fault_command_time_s"] = t
                    loss["reaction_time_s"] = t - loss["from_s"]

    def on_period(self, rec: PeriodRecord) -> None:
        if self.open:
            self._decide(rec.seq, rec.sim_time_s, final=False)

    def _decide(self, seq: int, now_s: float, *, final: bool) -> None:
        limit = self.th["reaction_max_s"]
        still = []
        for loss in self.open:
            deadline = loss["from_s"] + limit
            reaction = loss["reaction_time_s"]
            if loss["frames_sent_during_loss"]:
                if now_s > deadline or final:
                    loss["decided"] = True
                    self.undecidable(seq, deadline, {
                        "message": loss["message"], "from_s": loss["from_s"],
                        "problem": f"the bench sent {loss['frames_sent_during_loss']} "
                                   f"{loss['message']} frame(s) during the drop-out"})
                else:
                    still.append(loss)
            elif reaction is not None and reaction <= limit:
                loss["decided"] = True
                self.exercise(seq, loss["fault_command_time_s"],
                              {"message": loss["message"], "reaction_time_s": reaction})
            elif now_s > deadline:
                loss["decided"] = True
                self.violate(seq, deadline, {
                    "message": loss["message"], "from_s": loss["from_s"],
                    "reaction_time_s": reaction, "reaction_max_s": limit,
                    "problem": ("no FAULT command with IqRequest 0 within the deadline"
                                if reaction is None else "FAULT came too late")},
                    window_s=limit + 0.05)
            elif final and loss["from_s"] < now_s:
                loss["decided"] = True
                self.undecidable(seq, now_s, {
                    "message": loss["message"], "from_s": loss["from_s"],
                    "problem": "the run ended before the reaction deadline"})
            else:
                still.append(loss)
        self.open = still

    def close(self, end: RunEnd) -> None:
        self._decide(end.seq, end.sim_time_s, final=True)

    def figures(self) -> dict[str, Any]:
        reactions = [x["reaction_time_s"] for x in self.losses if x["reaction_time_s"] is not None]
        return {
            "injections": [{k: v for k, v in x.items() if k != "decided"} for x in self.losses],
            "reaction_times_s": [x["reaction_time_s"] for x in self.losses],
            "worst_reaction_s": max(reactions) if reactions else None,
            "not_reached": sum(1 for x in self.losses if not x["decided"]),
            "ignored_injections": self.ignored,
        }
