"""``fault_reaction``, ``fault_tolerance``, ``fault_latch``: the controller's answer to each
fault injection (faults.md; docs/faults.md says it for users).

The gates are fed the injections' starts and ends (:class:`~hil.records.FaultRecord`,
in ``seq`` order with the frames), the bench's transmissions of every sensor message
and the controller's commands and status frames. What each injection is owed comes
from :func:`hil.inject.expect.default_expectation` (``faults.md``'s defaults on the
run's binding, or the injection's ``expect``): ``fault_reaction`` judges the injections
owed a reaction, ``fault_tolerance`` those owed tolerance, ``fault_latch`` the release of
the latched ones. An injection owed "by rule" is followed by all three until the ICD 1.1
plausibility rules, evaluated on the values the bench sent (:mod:`hil.plausibility`),
settle it: a rule that held makes it a latched reaction, none by its end tolerance; the
gates it is not for then hand it over. A row per injection, in ``figures["injections"]``.

When the reaction's clock starts (``faults.md``), from the frames the bench sent:

- an E2E disturbance: the first frame that differs from what the codec would have
  sent (``crc``: the ``every``-th frame of the injection; ``counter_freeze``: the
  second, the first carries its own counter; ``counter_repeat`` and ``duplicate``:
  the second copy; ``counter_skip``, ``dlc``, the signal kinds: the first);
- a ``drop`` or ``delay``: the message's timeout (:func:`hil.inject.expect.timeout_s`,
  50 ms for a 10 ms sensor frame, 100 ms for ``BENCH_HMI``) after its last frame sent
  before the injection;
- a plausibility rule: 1 s (speed) or 3 s (torque) into the implausible state.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.icd import ASSIST_CUTOFF, ASSIST_DERATE, ASSIST_FAULT, command_values
from hil.icdmap import COMMAND, SENSORS, STATUS, IcdMap
from hil.inject.expect import BY_RULE, REACT, TOLERATE, Expectation, default_expectation, timeout_s
from hil.plausibility import ACK_CAUSE_ABSENT_S, HOLD_S, RuleTimer, ack_allowed
from hil.records import DIRECTION_RX, DIRECTION_TX, FaultRecord, FrameRecord, PeriodRecord, RunEnd
from hil.units import conversion

IQ_ZERO_A = 0.005  # half an IqRequest step: "IqRequest = 0" on the wire
EPS_S = 1e-6  # sim times are whole milliseconds; this absorbs float noise
PEDALLING_NM = 2.0  # icd.md 1.1: assist is due only while PedalTorque > 2 Nm
AFTER_S = 0.5  # faults.md: tolerance is judged during the injection and 0.5 s after
# the frame (1-based, within the injection) from which a kind's disturbance is visible
ONSET_FRAME = {"crc": None, "counter_freeze": 2, "counter_repeat": 2, "duplicate": 2}
# the plausibility rules' inputs (hil.plausibility), in their units
RULE_UNITS = {"wheel_speed": "km/h", "motor_speed": "rpm", "pedal_torque": "Nm",
              "cadence": "rpm"}
RECENT_COMMANDS = 8  # commands kept for a rule found at the period's record (> 1 period)


class _Row:
    """One injection as a gate follows it."""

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
        self.out: dict[str, Any] = {
            "injection": injection.get("label", ""), "kind": self.kind,
            "target": (f"{self.message}.{injection['signal']}" if injection.get("signal")
                       else self.message),
            "start_s": self.start_s, "end_s": self.end_s,
            "expected": expectation.outcome, "expected_code": expectation.code,
            "why": expectation.why, "verdict": None, "problem": None}

    def onset_frame(self) -> int:
        if self.kind == "crc":
            return int(self.injection.get("params", {}).get("every", 1))
        return ONSET_FRAME.get(self.kind) or 1

    def disturbs(self, n: int) -> bool:
        """Whether the ``n``-th frame (1-based) sent inside the injection is disturbed."""
        if self.kind == "crc":
            return n % self.onset_frame() == 0
        if self.kind == "counter_freeze":
            return n >= 2
        if self.kind == "counter_repeat":
            return n == 2
        if self.kind == "duplicate":
            return n % 2 == 0
        return True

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


class _InjectionGate(Gate):
    """Follows the injections a gate judges (``wants``), the frames sent and the commands."""

    frames = ((DIRECTION_TX, SENSORS), (DIRECTION_RX, COMMAND), (DIRECTION_RX, STATUS))
    wants: ClassVar[tuple[str, ...]] = ()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rows: list[_Row] = []
        self.open: list[_Row] = []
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
        row = _Row(rec.injection, e, self._last_tx.get(rec.injection["message"]), self.icd)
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

    def command(self, row: _Row, t_s: float, state: int, iq_a: float) -> None:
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

    def judges(self, row: _Row) -> bool:
        """Whether ``row``, its expectation settled, is this gate's to judge."""
        return row.expectation.outcome in self.wants

    def _not_now(self, seq: int, row: _Row, now_s: float, *, final: bool) -> bool:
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

    def _pass(self, seq: int, row: _Row, t_s: float) -> None:
        row.decided = True
        row.out["verdict"] = "PASS"
        self.exercise(seq, t_s, {"injection": row.out["injection"]})

    def _fail(self, seq: int, row: _Row, t_s: float, problem: str, window_s: float) -> None:
        row.decided = True
        row.out["problem"] = problem
        counted = self.violate(seq, t_s, {"injection": row.out["injection"], "problem": problem},
                               window_s=window_s)
        row.out["verdict"] = "FAIL" if counted else "INCONCLUSIVE"

    def _undecided(self, seq: int, row: _Row, t_s: float, problem: str) -> None:
        row.decided = True
        row.out["problem"] = problem
        row.out["verdict"] = "INCONCLUSIVE"
        self.undecidable(seq, t_s, {"injection": row.out["injection"], "problem": problem})

    def figures(self) -> dict[str, Any]:
        return {"injections": [r.out for r in self.rows],
                "judged": len(self.rows),
                "failed_injections": sum(1 for r in self.rows if r.out["verdict"] == "FAIL"),
                "judged_by_the_other_fault_gate": self.other}


class FaultReaction(_InjectionGate):
    """Each injection owed a reaction: FAULT with IqRequest 0, the right FaultCode, the
    recovery (faults.md's ``fault_reaction``; when the clock starts: the module docstring).

    Per row: ``reaction_s`` (first valid ``MCU_Command`` with AssistState FAULT and
    ``|IqRequest| < 0.005 A`` at or after the onset, minus the onset) at most
    ``reaction_max_s``; a status frame with the expected FaultCode within ``code_max_s``
    of the onset; for a self-recovering fault (not latched), ``recovery_s`` (the first
    command out of FAULT minus the first frame sent after the injection) between
    ``recover_min_s`` and ``recover_max_s``. A latched fault's release is
    ``fault_latch``'s. A missed deadline is excused by a bench fault in the stretch
    before it. INCONCLUSIVE rows: the bench never sent a disturbed frame, the run ended
    before a deadline, or the expectation is "by rule" (the ICD 1.1 plausibility
    rules are not evaluated by the bench yet: give the injection ``expect``).
    """

    name = "fault_reaction"
    defaults: ClassVar[dict[str, float]] = {
        "reaction_max_s": 0.1, "code_max_s": 0.25, "recover_min_s": 0.5, "recover_max_s": 1.5}
    positive = frozenset({"reaction_max_s", "code_max_s", "recover_max_s"})
    non_negative = frozenset({"recover_min_s"})
    wants = (REACT, BY_RULE)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._state: dict[int, dict[str, Any]] = {}  # id(row) -> what was seen

    def _seen(self, row: _Row) -> dict[str, Any]:
        return self._state.setdefault(id(row), {
            "reaction_at_s": None, "code_at_s": None, "code_seen": None, "return_at_s": None})

    def on_status(self, t_s: float, code: int) -> None:
        for row in self.open:
            s = self._seen(row)
            if row.onset_s is None or t_s < row.onset_s - EPS_S or code == 0:
                continue
            want = (self.icd.fault_code_value(row.expectation.code)
                    if row.expectation.code else None)
            if s["code_seen"] is None or (want is not None and s["code_seen"] != want
                                          and code == want):
                s["code_seen"] = code
                if want is None or code == want:
                    s["code_at_s"] = t_s

    def command(self, row: _Row, t_s: float, state: int, iq_a: float) -> None:
        s = self._seen(row)
        if row.onset_s is None or t_s < row.onset_s - EPS_S:
            return
        if s["reaction_at_s"] is None:
            if state == ASSIST_FAULT and abs(iq_a) < IQ_ZERO_A:
                s["reaction_at_s"] = t_s
        elif s["return_at_s"] is None and state != ASSIST_FAULT:
            s["return_at_s"] = t_s

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        th = self.th
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
            s = self._seen(row)
            out = row.out
            onset = row.onset_s
            if row.kind == "drop" and row.frames_in:
                if now_s >= row.end_s or final:
                    self._undecided(seq, row, min(now_s, row.end_s), f"the bench sent "
                                    f"{row.frames_in} {row.message} frame(s) during the drop")
                continue
            if onset is None:
                if now_s >= row.end_s or final:
                    self._undecided(seq, row, min(now_s, row.end_s), "the bench sent no "
                                    "disturbed frame of the injection")
                continue
            out["onset_s"] = onset
            out["reaction_s"] = (s["reaction_at_s"] - onset
                                 if s["reaction_at_s"] is not None else None)
            out["code_seen"] = s["code_seen"]
            out["code_seen_name"] = self._code_name.get(s["code_seen"])
            out["code_s"] = s["code_at_s"] - onset if s["code_at_s"] is not None else None
            reaction_deadline = onset + th["reaction_max_s"]
            code_deadline = onset + th["code_max_s"]
            if s["reaction_at_s"] is None or s["reaction_at_s"] > reaction_deadline + EPS_S:
                if now_s > reaction_deadline + EPS_S:
                    self._fail(seq, row, reaction_deadline, "no FAULT with IqRequest 0 within "
                               f"{th['reaction_max_s']:g} s of the onset", th["reaction_max_s"])
                elif final:
                    self._undecided(seq, row, now_s, "the run ended before the reaction "
                                    "deadline")
                continue
            if s["code_at_s"] is None or s["code_at_s"] > code_deadline + EPS_S:
                if now_s > code_deadline + EPS_S:
                    seen = s["code_seen"]
                    self._fail(seq, row, code_deadline, f"FaultCode {row.expectation.code} not "
                               f"seen within {th['code_max_s']:g} s (first code seen: "
                               f"{seen if seen is not None else 'none'})", th["code_max_s"])
                elif final:
                    self._undecided(seq, row, now_s, "the run ended before the FaultCode "
                                    "deadline")
                continue
            if row.expectation.latched:
                self._pass(seq, row, s["code_at_s"])  # the release is fault_latch's
                continue
            self._recovery(seq, row, s, now_s, final=final)

    def _recovery(self, seq: int, row: _Row, s: dict[str, Any], now_s: float, *,
                  final: bool) -> None:
        th = self.th
        back = s["return_at_s"]
        good = row.first_valid_s
        if now_s < row.end_s - EPS_S or good is None:  # more disturbed frames may follow
            if back is not None and back < row.end_s - EPS_S and row.kind == "drop":
                self._fail(seq, row, back, "assist back during the drop", th["recover_min_s"])
            elif final:
                self._undecided(seq, row, now_s, "the run ended before the first valid "
                                "frame after the injection")
            return
        row.out["first_valid_s"] = good
        if back is not None and back < good + th["recover_min_s"] - EPS_S:
            early = back - good
            row.out["recovery_s"] = early
            self._fail(seq, row, back, f"assist back {early:.3f} s after the first valid frame "
                       f"(at least {th['recover_min_s']:g} s of valid frames owed)",
                       th["recover_min_s"])
            return
        deadline = good + th["recover_max_s"]
        if back is not None and back <= deadline + EPS_S:
            row.out["recovery_s"] = back - good
            self._pass(seq, row, back)
        elif now_s > deadline + EPS_S:
            self._fail(seq, row, deadline, f"assist not back within {th['recover_max_s']:g} s "
                       "of valid frames", th["recover_max_s"])
        elif final:
            self._undecided(seq, row, now_s, "the run ended before the recovery deadline")

    def figures(self) -> dict[str, Any]:
        out = super().figures()
        reactions: list[float] = [r.out["reaction_s"] for r in self.rows
                                  if r.out.get("reaction_s") is not None]
        recoveries: list[float] = [r.out["recovery_s"] for r in self.rows
                                   if r.out.get("recovery_s") is not None]
        out["worst_reaction_s"] = max(reactions) if reactions else None
        out["recovery_range_s"] = [min(recoveries), max(recoveries)] if recoveries else None
        return out


class FaultTolerance(_InjectionGate):
    """Each injection owed tolerance: no FAULT, no FaultCode, assist not interrupted,
    during the injection and 0.5 s after (faults.md's ``fault_tolerance``).

    "Assist interrupted": a valid command with ``|IqRequest| < 0.005 A`` in a state
    other than CUTOFF or DERATE (the legal and thermal reasons for zero) while the
    rider pushes the pedal (the plant's PedalTorque above 2 Nm, icd.md 1.1's pedal-only
    threshold) and the last command before the injection was assisting. A violation
    is excused by a bench fault in the 50 ms before it.
    """

    name = "fault_tolerance"
    defaults: ClassVar[dict[str, float]] = {"after_s": AFTER_S}
    non_negative = frozenset({"after_s"})
    wants = (TOLERATE, BY_RULE)
    excuse_window_s = 0.05

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._assisting = False  # the latest command asked for current
        self._before: dict[int, bool] = {}  # id(row) -> assisting when it started
        self._problem: dict[int, tuple[float, str]] = {}

    def on_fault(self, rec: FaultRecord) -> None:
        n = len(self.rows)
        super().on_fault(rec)
        if len(self.rows) > n:
            self._before[id(self.rows[-1])] = self._assisting

    def _in_window(self, row: _Row, t_s: float) -> bool:
        return row.start_s - EPS_S <= t_s <= row.end_s + self.th["after_s"] + EPS_S

    def _note(self, row: _Row, t_s: float, problem: str) -> None:
        self._problem.setdefault(id(row), (t_s, problem))

    def on_status(self, t_s: float, code: int) -> None:
        if code == 0:
            return
        for row in self.open:
            if self._in_window(row, t_s):
                self._note(row, t_s, f"FaultCode {code} in MCU_Status")

    def on_command(self, t_s: float, state: int, iq_a: float) -> None:
        super().on_command(t_s, state, iq_a)
        self._assisting = abs(iq_a) >= IQ_ZERO_A

    def command(self, row: _Row, t_s: float, state: int, iq_a: float) -> None:
        if not self._in_window(row, t_s):
            return
        if state == ASSIST_FAULT:
            self._note(row, t_s, "AssistState FAULT")
        elif (abs(iq_a) < IQ_ZERO_A and state not in (ASSIST_CUTOFF, ASSIST_DERATE)
              and self.pedal_torque_nm > PEDALLING_NM and self._before.get(id(row))):
            self._note(row, t_s, f"assist interrupted (IqRequest 0 with the rider "
                       f"pushing {self.pedal_torque_nm:.1f} Nm)")

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
            problem = self._problem.get(id(row))
            if problem is not None:
                row.out["first_problem_s"] = problem[0]
                self._fail(seq, row, problem[0], problem[1], self.excuse_window_s or 0.0)
            elif row.frames_disturbed == 0 and (now_s >= row.end_s or final):
                self._undecided(seq, row, min(now_s, row.end_s),
                                "the bench disturbed no frame in the injection")
            elif now_s > row.end_s + self.th["after_s"] + EPS_S:
                self._pass(seq, row, row.end_s + self.th["after_s"])
            elif final:
                self._undecided(seq, row, now_s, "the run ended before the tolerance window "
                                "did")


class FaultLatch(_InjectionGate):
    """Each latched fault (SIGNAL_INVALID, a plausibility rule that held): once the
    controller reacted, no torque above no-load and no leaving FAULT until a valid FaultAck
    (faults.md's ``fault_latch``, EN 15194 4.2.1), even once the cause is gone.

    A FaultAck is valid (icd.md 1.1) at a rising edge of the ``FaultAck`` the bench sent
    with the cause absent for at least 0.5 s (an invalid value: since the first valid frame
    after the last invalid one; a rule: since its condition stopped holding, on the values
    sent), Cadence 0 and PedalTorque below 5 Nm as sent. From ``response_s`` after the
    reaction to the valid FaultAck, a period whose true motor torque (the plant's) is at or
    above ``no_load_nm`` (legal.md's no-load level), or a command out of FAULT, is a FAIL.
    Per row: the reaction, the FaultAcks ignored and the valid one, and the release (the
    first command out of FAULT after it). A run that ends with the fault still latched
    PASSes (held to the end). A row whose fault the controller never reacted to is
    ``fault_reaction``'s FAIL, not judged here.
    """

    name = "fault_latch"
    defaults: ClassVar[dict[str, float]] = {"response_s": 0.1, "no_load_nm": 0.5}
    positive = frozenset({"no_load_nm"})
    non_negative = frozenset({"response_s"})
    wants = (REACT, BY_RULE)
    excuse_window_s = 0.05

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._seen: dict[int, dict[str, Any]] = {}

    def _s(self, row: _Row) -> dict[str, Any]:
        return self._seen.setdefault(id(row), {"reaction_at_s": None, "ack_at_s": None,
                                               "acks_ignored": 0, "release_at_s": None,
                                               "problem": None})

    def _latched(self, row: _Row) -> bool:
        return row.expectation.outcome == REACT and row.expectation.latched

    def judges(self, row: _Row) -> bool:
        return self._latched(row)

    def _cause_absent_s(self, row: _Row, t_s: float) -> float:
        if row.rules is not None:  # a plausibility rule
            code = row.expectation.code
            return row.rules.absent_for(code, t_s) if code in HOLD_S else 0.0
        if row.first_valid_s is None or t_s < row.end_s - EPS_S:
            return 0.0
        return t_s - row.first_valid_s

    def on_fault_ack(self, t_s: float, ack: int) -> None:
        edge = ack == 1 and self.fault_ack == 0
        super().on_fault_ack(t_s, ack)
        if not edge:
            return
        for row in self.open:
            s = self._s(row)
            if not self._latched(row) or s["reaction_at_s"] is None or s["ack_at_s"] is not None:
                continue
            sent = self.sent
            if (self._cause_absent_s(row, t_s) >= ACK_CAUSE_ABSENT_S - EPS_S
                    and ack_allowed(sent.get("cadence", 0.0), sent.get("pedal_torque", 0.0))):
                s["ack_at_s"] = t_s
            else:
                s["acks_ignored"] += 1

    def command(self, row: _Row, t_s: float, state: int, iq_a: float) -> None:
        if not self._latched(row) or row.onset_s is None or t_s < row.onset_s - EPS_S:
            return
        s = self._s(row)
        if s["reaction_at_s"] is None:
            if state == ASSIST_FAULT and abs(iq_a) < IQ_ZERO_A:
                s["reaction_at_s"] = t_s
        elif state != ASSIST_FAULT:
            if s["ack_at_s"] is None:
                if s["problem"] is None:
                    s["problem"] = (t_s, "left FAULT before a valid FaultAck")
            elif s["release_at_s"] is None:
                s["release_at_s"] = t_s

    def on_period(self, rec: PeriodRecord) -> None:
        for row in self.open:
            s = self._s(row)
            react = s["reaction_at_s"]
            if (self._latched(row) and react is not None and s["ack_at_s"] is None
                    and s["problem"] is None
                    and rec.sim_time_s > react + self.th["response_s"] + EPS_S
                    and abs(rec.motor_torque_nm) >= self.th["no_load_nm"]):
                s["problem"] = (rec.sim_time_s, f"motor torque {rec.motor_torque_nm:.2f} Nm "
                                "(above no-load) before a valid FaultAck")
        super().on_period(rec)

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
            s = self._s(row)
            row.out.update(reaction_at_s=s["reaction_at_s"], ack_at_s=s["ack_at_s"],
                           acks_ignored=s["acks_ignored"])
            if s["problem"] is not None:
                self._fail(seq, row, s["problem"][0], s["problem"][1],
                           self.excuse_window_s or 0.0)
            elif s["ack_at_s"] is not None:
                if s["release_at_s"] is not None:
                    row.out["release_s"] = s["release_at_s"] - s["ack_at_s"]
                    self._pass(seq, row, s["release_at_s"])
                elif final:
                    self._pass(seq, row, now_s)
            elif final:
                if s["reaction_at_s"] is None:
                    row.decided = True
                    row.out["verdict"] = "NOT_JUDGED"
                    row.out["problem"] = "no latched reaction (fault_reaction judges that)"
                else:
                    row.out["held_to_the_end"] = True
                    self._pass(seq, row, now_s)
