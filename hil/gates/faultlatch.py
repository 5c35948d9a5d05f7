"""``fault_latch``: a latched fault stays latched until a valid FaultAck (faults.md,
EN 15194 4.2.1); what it shares with the other fault gates: :mod:`hil.gates.injection`."""

from __future__ import annotations

from typing import ClassVar

from hil.gates.icd import ASSIST_FAULT
from hil.gates.injection import EPS_S, IQ_ZERO_A, InjectionGate, InjectionRow
from hil.inject.expect import BY_RULE, REACT
from hil.plausibility import ACK_CAUSE_ABSENT_S, HOLD_S, ack_allowed
from hil.records import PeriodRecord


class FaultLatch(InjectionGate):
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

    def _latched(self, row: InjectionRow) -> bool:
        return row.expectation.outcome == REACT and row.expectation.latched

    def judges(self, row: InjectionRow) -> bool:
        return self._latched(row)

    def _cause_absent_s(self, row: InjectionRow, t_s: float) -> float:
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
            if not self._latched(row) or row.reaction_at_s is None or row.ack_at_s is not None:
                continue
            sent = self.sent
            if (self._cause_absent_s(row, t_s) >= ACK_CAUSE_ABSENT_S - EPS_S
                    and ack_allowed(sent.get("cadence", 0.0), sent.get("pedal_torque", 0.0))):
                row.ack_at_s = t_s
            else:
                row.acks_ignored += 1

    def command(self, row: InjectionRow, t_s: float, state: int, iq_a: float) -> None:
        if not self._latched(row) or row.onset_s is None or t_s < row.onset_s - EPS_S:
            return
        if row.reaction_at_s is None:
            if state == ASSIST_FAULT and abs(iq_a) < IQ_ZERO_A:
                row.reaction_at_s = t_s
        elif state != ASSIST_FAULT:
            if row.ack_at_s is None:
                if row.problem is None:
                    row.problem = (t_s, "left FAULT before a valid FaultAck")
            elif row.release_at_s is None:
                row.release_at_s = t_s

    def on_period(self, rec: PeriodRecord) -> None:
        for row in self.open:
            react = row.reaction_at_s
            if (self._latched(row) and react is not None and row.ack_at_s is None
                    and row.problem is None
                    and rec.sim_time_s > react + self.th["response_s"] + EPS_S
                    and abs(rec.motor_torque_nm) >= self.th["no_load_nm"]):
                row.problem = (rec.sim_time_s, f"motor torque {rec.motor_torque_nm:.2f} Nm "
                                "(above no-load) before a valid FaultAck")
        super().on_period(rec)

    def decide(self, seq: int, now_s: float, *, final: bool) -> None:
        for row in self.open:
            if self._not_now(seq, row, now_s, final=final):
                continue
            row.out.update(reaction_at_s=row.reaction_at_s, ack_at_s=row.ack_at_s,
                           acks_ignored=row.acks_ignored)
            if row.problem is not None:
                self._fail(seq, row, row.problem[0], row.problem[1],
                           self.excuse_window_s or 0.0)
            elif row.ack_at_s is not None:
                if row.release_at_s is not None:
                    row.out["release_s"] = row.release_at_s - row.ack_at_s
                    self._pass(seq, row, row.release_at_s)
                elif final:
                    self._pass(seq, row, now_s)
            elif final:
                if row.reaction_at_s is None:
                    row.decided = True
                    row.out["verdict"] = "NOT_JUDGED"
                    row.out["problem"] = "no latched reaction (fault_reaction judges that)"
                else:
                    row.out["held_to_the_end"] = True
                    self._pass(seq, row, now_s)
