"""``fault_reaction`` and ``fault_tolerance``: the controller's answer to each fault
injection (faults.md; docs/faults.md says it for users); ``fault_latch`` is in
:mod:`hil.gates.faultlatch`, what the three share in :mod:`hil.gates.injection`.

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
"""

from __future__ import annotations

from typing import Any, ClassVar

from hil.gates.icd import ASSIST_CUTOFF, ASSIST_DERATE, ASSIST_FAULT
from hil.gates.injection import EPS_S, IQ_ZERO_A, InjectionGate, InjectionRow
from hil.inject.expect import BY_RULE, REACT, TOLERATE
from hil.records import FaultRecord

# icd.md 1.1: assist is due only while PedalTorque > 2 Nm; the controller reads it one
# period late and in 0.01 Nm steps, so "the rider pushes" is judged 0.5 Nm above that (a
# controller dropping assist at a rider torque of 2.003 Nm it saw as 2.00 obeys the ICD)
PEDALLING_NM = 2.5
AFTER_S = 0.5  # faults.md: tolerance is judged during the injection and 0.5 s after


class FaultReaction(InjectionGate):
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

    def on_status(self, t_s: float, code: int) -> None:
        for row in self.open:
            if row.onset_s is None or t_s < row.onset_s - EPS_S or code == 0:
                continue
            want = (self.icd.fault_code_value(row.expectation.code)
                    if row.expectation.code else None)
            if row.code_seen is None or (want is not None and row.code_seen != want
                                          and code == want):
                row.code_seen = code
                if want is None or code == want:
                    row.code_at_s = t_s

    def command(self, row: InjectionRow, t_s: float, state: int, iq_a: float) -> None:
        if row.onset_s is None or t_s < row.onset_s - EPS_S:
            return
        if row.reaction_at_s is None:
            if state == ASSIST_FAULT and abs(iq_a) < IQ_ZERO_A:
                row.reaction_at_s = t_s
        elif row.return_at_s is None and state != ASSIST_FAULT:
            row.return_at_s = t_s

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        th = self.th
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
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
            out["reaction_s"] = (row.reaction_at_s - onset
                                 if row.reaction_at_s is not None else None)
            out["code_seen"] = row.code_seen
            out["code_seen_name"] = (self._code_name.get(row.code_seen)
                                     if row.code_seen is not None else None)
            out["code_s"] = row.code_at_s - onset if row.code_at_s is not None else None
            reaction_deadline = onset + th["reaction_max_s"]
            code_deadline = onset + th["code_max_s"]
            if row.reaction_at_s is None or row.reaction_at_s > reaction_deadline + EPS_S:
                if now_s > reaction_deadline + EPS_S:
                    self._fail(seq, row, reaction_deadline, "no FAULT with IqRequest 0 within "
                               f"{th['reaction_max_s']:g} s of the onset", th["reaction_max_s"])
                elif final:
                    self._undecided(seq, row, now_s, "the run ended before the reaction "
                                    "deadline")
                continue
            if row.code_at_s is None or row.code_at_s > code_deadline + EPS_S:
                if now_s > code_deadline + EPS_S:
                    seen = row.code_seen
                    self._fail(seq, row, code_deadline, f"FaultCode {row.expectation.code} not "
                               f"seen within {th['code_max_s']:g} s (first code seen: "
                               f"{seen if seen is not None else 'none'})", th["code_max_s"])
                elif final:
                    self._undecided(seq, row, now_s, "the run ended before the FaultCode "
                                    "deadline")
                continue
            if row.expectation.latched:
                self._pass(seq, row, row.code_at_s)  # the release is fault_latch's
                continue
            self._recovery(seq, row, now_s, final=final)

    def _recovery(self, seq: int, row: InjectionRow, now_s: float, *, final: bool) -> None:
        th = self.th
        back = row.return_at_s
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


class FaultTolerance(InjectionGate):
    """Each injection owed tolerance: no FAULT, no FaultCode, assist not interrupted,
    during the injection and 0.5 s after (faults.md's ``fault_tolerance``).

    "Assist interrupted": a valid command with ``|IqRequest| < 0.005 A`` in a state
    other than CUTOFF or DERATE (the legal and thermal reasons for zero) while the
    rider pushes the pedal (the plant's PedalTorque above 2.5 Nm: icd.md 1.1's pedal-only
    threshold of 2 Nm and a margin for the sensor's period of latency and its 0.01 Nm
    steps) and the last command before the injection was assisting. A violation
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

    def on_fault(self, rec: FaultRecord) -> None:
        n = len(self.rows)
        super().on_fault(rec)
        if len(self.rows) > n:
            self.rows[-1].assisting_before = self._assisting

    def _in_window(self, row: InjectionRow, t_s: float) -> bool:
        return row.start_s - EPS_S <= t_s <= row.end_s + self.th["after_s"] + EPS_S

    def _note(self, row: InjectionRow, t_s: float, problem: str) -> None:
        if row.problem is None:
            row.problem = (t_s, problem)

    def on_status(self, t_s: float, code: int) -> None:
        if code == 0:
            return
        for row in self.open:
            if self._in_window(row, t_s):
                self._note(row, t_s, f"FaultCode {code} in MCU_Status")

    def on_command(self, t_s: float, state: int, iq_a: float) -> None:
        super().on_command(t_s, state, iq_a)
        self._assisting = abs(iq_a) >= IQ_ZERO_A

    def command(self, row: InjectionRow, t_s: float, state: int, iq_a: float) -> None:
        if not self._in_window(row, t_s):
            return
        if state == ASSIST_FAULT:
            self._note(row, t_s, "AssistState FAULT")
        elif (abs(iq_a) < IQ_ZERO_A and state not in (ASSIST_CUTOFF, ASSIST_DERATE)
              and self.pedal_torque_nm > PEDALLING_NM and row.assisting_before):
            self._note(row, t_s, f"assist interrupted (IqRequest 0 with the rider "
                       f"pushing {self.pedal_torque_nm:.1f} Nm)")

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
            problem = row.problem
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
