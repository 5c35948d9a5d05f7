"""What the fault gates share: an injection as a gate follows it (:class:`InjectionRow`)
and the gate that follows the injections, the frames sent and the commands
(:class:`InjectionGate`). The gates: :mod:`hil.gates.faults` (``fault_reaction``,
``fault_tolerance``), :mod:`hil.gates.faultlatch` (``fault_latch``).

When a reaction's clock starts (``faults.md``), from the frames the bench sent:

- an E2E disturbance: the first frame that differs from what the codec would have
  sent (:mod:`hil.inject.kinds`: ``crc``: the ``every``-th frame of the injection;
  ``counter_freeze``: the second, the first carries its own counter;
  ``counter_repeat`` and ``duplicate``: the second copy; ``counter_skip``, ``dlc``,
  the signal kinds: the first);
- a ``drop`` or ``delay``: the message's timeout (:func:`hil.inject.expect.timeout_s`,
  50 ms for a 10 ms sensor frame, 100 ms for ``BENCH_HMI``) after its last frame sent
  before the injection;
- a plausibility rule: 1 s (speed) or 3 s (torque) into the implausible state.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.icd import command_values
from hil.icdmap import COMMAND, SENSORS, STATUS, IcdMap
from hil.inject.expect import BY_RULE, REACT, TOLERATE, Expectation, default_expectation, timeout_s
from hil.inject.kinds import disturbed, onset_frame
from hil.plausibility import HOLD_S, RuleTimer
from hil.records import DIRECTION_RX, DIRECTION_TX, FaultRecord, FrameRecord, PeriodRecord, RunEnd
from hil.units import conversion

IQ_ZERO_A = 0.005  # half an IqRequest step: "IqRequest = 0" on the wire
EPS_S = 1e-6  # sim times are whole milliseconds; this absorbs float noise
# the plausibility rules' inputs (hil.plausibility), in their units
RULE_UNITS = {"wheel_speed": "km/h", "motor_speed": "rpm", "pedal_torque": "Nm",
              "cadence": "rpm"}
RECENT_COMMANDS = 8  # commands kept for a rule found at the period's record (> 1 period)


class InjectionRow:
    """One injection as a gate follows it (each gate has rows of its own), and what that gate
    saw of the controller's answer."""

    def __init__(self, injection: dict[str, Any], expectation: Expectation,
                 last_tx_s: float | None, icd: IcdMap) -> None:
        self.injection = injection
        self.expectation = expectation
        self.kind: str = injection["kind"]
        self.message: str = injection["message"]
        self.start_s = float(injection["start_s"])
        self.end_s = self.start_s + float(injection["duration_s"])
        self.frames_in = 0  # frames of the message sent inside the injection
        self.frames_disturbed: int | None = None  # the bench's own count (its end record)
        self.onset_s: float | None = None
        if self.kind in ("drop", "delay") and last_tx_s is not None:
            self.onset_s = last_tx_s + timeout_s(icd, self.message)
        self.rules = RuleTimer() if expectation.outcome == BY_RULE else None
        self.last_disturbed_s: float | None = None
        # the first valid frame after the last disturbed one (a drop: after the drop)
        self.first_valid_s: float | None = None
        self.decided = False
        # what the judging gate saw (the times of the first valid command or status frame)
        self.reaction_at_s: float | None = None  # FAULT with IqRequest 0
        self.code_at_s: float | None = None  # the expected FaultCode
        self.code_seen: int | None = None  # the first FaultCode seen (the expected, if seen)
        self.return_at_s: float | None = None  # out of FAULT again
        self.ack_at_s: float | None = None  # the valid FaultAck
        self.acks_ignored = 0  # FaultAcks sent while not allowed
        self.release_at_s: float | None = None  # out of FAULT after the valid FaultAck
        self.problem: tuple[float, str] | None = None  # the first violation: when, what
        self.assisting_before = False  # the last command before it asked for current
        self.out: dict[str, Any] = {
            "injection": injection.get("label", ""), "kind": self.kind,
            "target": (f"{self.message}.{injection['signal']}" if injection.get("signal")
                       else self.message),
            "start_s": self.start_s, "end_s": self.end_s,
            "expected": expectation.outcome, "expected_code": expectation.code,
            "why": expectation.why, "verdict": None, "problem": None}

    def onset_frame(self) -> int:
        return onset_frame(self.kind, self.injection.get("params", {}))

    def disturbs(self, n: int) -> bool:
        """Whether the ``n``-th frame (1-based) sent inside the injection is disturbed."""
        return disturbed(self.kind, n, self.injection.get("params", {}))

    def tx(self, t_s: float) -> None:
        """A frame of the message was sent at ``t_s``."""
        if self.kind == "delay":  # the frames come late, and the first is the first valid
            if t_s >= self.start_s - EPS_S and self.first_valid_s is None:
                self.first_valid_s = t_s
            return
        if self.start_s - EPS_S <= t_s < self.end_s - EPS_S:
            self.frames_in += 1
            if self.kind != "drop" and self.disturbs(self.frames_in):
                if self.onset_s is None and self.rules is None:  # a rule sets its own
                    self.onset_s = t_s
                self.last_disturbed_s = t_s
                self.first_valid_s = None
                return
        if self.first_valid_s is None and (
                t_s >= self.end_s - EPS_S if self.kind == "drop"
                else self.last_disturbed_s is not None and t_s > self.last_disturbed_s + EPS_S):
            self.first_valid_s = t_s


class InjectionGate(Gate):
    """Follows the injections a gate judges (``wants``), the frames sent and the commands."""

    frames = ((DIRECTION_TX, SENSORS), (DIRECTION_RX, COMMAND), (DIRECTION_RX, STATUS))
    wants: ClassVar[tuple[str, ...]] = ()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rows: list[InjectionRow] = []
        self.open: list[InjectionRow] = []
        self.other = 0  # injections the other fault gate judges
        self._last_tx: dict[str, float] = {}
        self._sensor_names = {m.frame_id: m.name for m in self.icd.sensors}
        self.status_id = self.icd.status.frame_id
        self.fault_code = self.icd.fault_code_signal or ""
        self._code_name = {raw: name for name, raw in self.icd.fault_code_raw.items()}
        self.pedal_torque_nm = 0.0
        # the rule inputs as the bench sent them (message -> [(signal, quantity, scale, off)])
        self.sent: dict[str, float] = {}
        self._rule_src: dict[str, list[tuple[str, str, float, float]]] = {}
        for quantity, unit in RULE_UNITS.items():
            path = self.icd.sensor_signals.get(quantity)
            if path is not None:
                message, signal = path.split(".", 1)
                scale, offset = conversion(self.icd.sensor_units.get(quantity, unit), unit)
                self._rule_src.setdefault(message, []).append((signal, quantity, scale, offset))
        self.hmi_name = self.icd.hmi.name if self.icd.hmi is not None else None
        # the latest commands: a rule found to have held at the period's record is judged
        # from its onset, so the commands since go to its row again
        self._recent: deque[tuple[float, int, float]] = deque(maxlen=RECENT_COMMANDS)
        self.fault_ack = 0  # the FaultAck the bench sent last

    def on_fault(self, rec: FaultRecord) -> None:
        if rec.event != "start":
            for row in self.rows:
                if (row.injection.get("where") == rec.injection.get("where")
                        and row.start_s == rec.injection.get("start_s")):
                    row.frames_disturbed = int(rec.injection.get("frames_disturbed") or 0)
            return
        e = default_expectation(rec.injection, self.icd)
        if e.outcome not in self.wants:
            self.other += 1
            return
        row = InjectionRow(rec.injection, e, self._last_tx.get(rec.injection["message"]), self.icd)
        self.rows.append(row)
        self.open.append(row)

    def on_frame(self, rec: FrameRecord) -> None:
        t = rec.sim_time_s
        if rec.direction == DIRECTION_TX:
            name = self._sensor_names.get(rec.arbitration_id)
            if name is None:
                return
            for row in self.open:
                if row.message == name:
                    row.tx(t)
            self._last_tx[name] = t
            signals = rec.signals or {}
            for signal, quantity, scale, offset in self._rule_src.get(name, ()):
                if signal in signals and len(rec.data) == rec.dlc:
                    self.sent[quantity] = float(signals[signal]) * scale + offset
            if name == self.hmi_name and self.icd.fault_ack_signal in signals:
                self.on_fault_ack(t, int(signals[self.icd.fault_ack_signal]))
        elif rec.arbitration_id == self.status_id:
            if self.open and rec.signals is not None and not rec.errors and t >= 0.0:
                code = rec.signals.get(self.fault_code)
                if code is not None:
                    self.on_status(t, int(code))
        elif t >= 0.0:
            v = command_values(self.icd, rec)
            if v is not None:
                self.on_command(t, v[0], v[1])

    def on_status(self, t_s: float, code: int) -> None:  # pragma: no cover - overridden
        pass

    def on_fault_ack(self, t_s: float, ack: int) -> None:
        self.fault_ack = ack

    def on_command(self, t_s: float, state: int, iq_a: float) -> None:
        self._recent.append((t_s, state, iq_a))
        for row in self.open:
            self.command(row, t_s, state, iq_a)

    def command(self, row: InjectionRow, t_s: float, state: int, iq_a: float) -> None:
        """One valid command, for one open row (the gates' own reading of it)."""

    def on_period(self, rec: PeriodRecord) -> None:
        self.pedal_torque_nm = rec.pedal_torque_nm
        if self.open:
            self._rules(self.ctx.period_start_s)
            self.decide(rec.seq, rec.sim_time_s, final=False)
            self.open = [r for r in self.open if not r.decided]

    def _rules(self, t_s: float) -> None:
        """"By rule" rows: the ICD 1.1 plausibility rules on the values sent (by ``t_s``, the
        period's start, when its frames went out)."""
        for row in self.open:
            if row.rules is None:
                continue
            s = self.sent  # the timer runs on (fault_latch: when the cause went away)
            fired = row.rules.update(t_s, s.get("wheel_speed", 0.0), s.get("motor_speed"),
                                     s.get("pedal_torque"), s.get("cadence"))
            if row.expectation.outcome != BY_RULE:
                continue
            if fired and t_s <= row.end_s + EPS_S:
                rule = fired[0]
                since = row.rules.since[rule]
                assert since is not None
                row.onset_s = since + HOLD_S[rule]  # faults.md: 1 s (3 s) into the state
                row.expectation = Expectation(REACT, rule, latched=True,
                                              why=f"by rule: {rule} held for more than "
                                                  f"{HOLD_S[rule]:g} s on the values sent")
                row.out.update(expected=REACT, expected_code=rule, why=row.expectation.why)
                for command in self._recent:  # those since the onset, seen before it was
                    if command[0] >= row.onset_s - EPS_S:
                        self.command(row, *command)
            elif t_s > row.end_s + EPS_S:
                row.expectation = Expectation(TOLERATE, why="by rule: no ICD 1.1 "
                                              "plausibility rule held on the values sent")
                row.out.update(expected=TOLERATE, why=row.expectation.why)

    def close(self, end: RunEnd) -> None:
        self.decide(end.seq, end.sim_time_s, final=True)
        self.open = []

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:  # pragma: no cover
        pass

    def judges(self, row: InjectionRow) -> bool:
        """Whether ``row``, its expectation settled, is this gate's to judge."""
        return row.expectation.outcome in self.wants

    def _not_now(self, seq: int, row: InjectionRow, now_s: float, *, final: bool) -> bool:
        """True when ``row`` is not for this gate to decide now: still "by rule" (no rule
        has held yet; INCONCLUSIVE if the run ended so), or settled as the other gate's
        (handed over: out of this gate's rows)."""
        if row.expectation.outcome == BY_RULE:
            if final:
                self._undecided(seq, row, now_s, "the run ended before the injection did")
            return True
        if not self.judges(row):
            row.decided = True
            self.rows.remove(row)
            self.other += 1
            return True
        return False

    def _pass(self, seq: int, row: InjectionRow, t_s: float) -> None:
        row.decided = True
        row.out["verdict"] = "PASS"
        self.exercise(seq, t_s, {"injection": row.out["injection"]})

    def _fail(self, seq: int, row: InjectionRow, t_s: float, problem: str, window_s: float) -> None:
        row.decided = True
        row.out["problem"] = problem
        counted = self.violate(seq, t_s, {"injection": row.out["injection"], "problem": problem},
                               window_s=window_s)
        row.out["verdict"] = "FAIL" if counted else "INCONCLUSIVE"

    def _undecided(self, seq: int, row: InjectionRow, t_s: float, problem: str) -> None:
        row.decided = True
        row.out["problem"] = problem
        row.out["verdict"] = "INCONCLUSIVE"
        self.undecidable(seq, t_s, {"injection": row.out["injection"], "problem": problem})

    def figures(self) -> dict[str, Any]:
        return {"injections": [r.out for r in self.rows],
                "judged": len(self.rows),
                "failed_injections": sum(1 for r in self.rows if r.out["verdict"] == "FAIL"),
                "judged_by_the_other_fault_gate": self.other}

