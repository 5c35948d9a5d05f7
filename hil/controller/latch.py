"""The reference controller's latched faults (ICD 1.1; EN 15194 4.2.1: a hazardous
malfunction needs a user action to restart).

    SIGNAL_INVALID       a frame carrying a reserved invalid value (it decodes out of the
                         DBC range); the cause is gone from the first valid frame after
    SPEED_PLAUSIBILITY   hil.plausibility's speed rule held for more than 1 s
    TORQUE_PLAUSIBILITY  hil.plausibility's torque rule held for more than 3 s

A latched fault holds (IqRequest 0, AssistState FAULT, its FaultCode outranking a comms
code) after its cause has gone, until a FaultAck rising edge that arrives with the cause
absent for at least 0.5 s, Cadence 0 and PedalTorque below 5 Nm. An edge at any other
time is ignored; a FaultAck already held when the fault latches is no edge. Times are
the controller's time base in milliseconds.

Variants (``hil.controller.faults``): ``no-plausibility`` evaluates no plausibility rule;
``no-latch`` lets a latched fault clear on its own once its cause has been gone 0.5 s.
"""

from __future__ import annotations

import logging

from hil.plausibility import (
    ACK_CAUSE_ABSENT_S,
    SPEED_PLAUSIBILITY,
    TORQUE_PLAUSIBILITY,
    RuleTimer,
    ack_allowed,
)

logger = logging.getLogger(__name__)

FAULT_SPEED_PLAUSIBILITY = 7
FAULT_TORQUE_PLAUSIBILITY = 8
FAULT_SIGNAL_INVALID = 9
_CODES = {SPEED_PLAUSIBILITY: FAULT_SPEED_PLAUSIBILITY,
          TORQUE_PLAUSIBILITY: FAULT_TORQUE_PLAUSIBILITY}
_NAMES = {FAULT_SPEED_PLAUSIBILITY: SPEED_PLAUSIBILITY,
          FAULT_TORQUE_PLAUSIBILITY: TORQUE_PLAUSIBILITY, FAULT_SIGNAL_INVALID: "SIGNAL_INVALID"}


class LatchedFaults:
    """The latched fault, if any (``code``, 0: none), and its release."""

    def __init__(self, *, plausibility: bool = True, latch: bool = True) -> None:
        self.plausibility = plausibility
        self.latch = latch
        self.code = 0
        self.rules = RuleTimer()
        self._invalid: set[str] = set()  # messages whose latest frame carried one
        self._valid_since_ms: float | None = None  # every such message valid again since
        self._ack = 0  # the FaultAck last seen
        self.released = 0  # latched faults released by a valid FaultAck (for the log)

    def invalid_frame(self, t_ms: float, message: str) -> None:
        """A frame of ``message`` carried a reserved invalid value."""
        self._invalid.add(message)
        self._valid_since_ms = None
        self._latch(FAULT_SIGNAL_INVALID, t_ms, message)

    def valid_frame(self, t_ms: float, message: str) -> None:
        """A frame of ``message`` arrived valid (the invalid value's cause may be gone)."""
        if message in self._invalid:
            self._invalid.discard(message)
            if not self._invalid:
                self._valid_since_ms = t_ms

    def _latch(self, code: int, t_ms: float, what: str) -> None:
        if self.code:
            return
        self.code = code
        logger.warning("%s (%s) at %.1f ms -> FAULT, latched", _NAMES[code], what, t_ms)

    def _absent_s(self, t_ms: float) -> float:
        if self.code == FAULT_SIGNAL_INVALID:
            since = self._valid_since_ms
            return 0.0 if since is None else (t_ms - since) / 1e3
        rule = _NAMES[self.code]
        return self.rules.absent_for(rule, t_ms / 1e3)

    def update(self, t_ms: float, wheel_kmh: float, motor_rpm: float | None,
               pedal_torque_nm: float | None, cadence_rpm: float | None,
               fault_ack: int | None) -> int:
        """One control step: evaluate the rules, latch, release; the latched code (0: none)."""
        if self.plausibility:
            for rule in self.rules.update(t_ms / 1e3, wheel_kmh, motor_rpm, pedal_torque_nm,
                                          cadence_rpm):
                self._latch(_CODES[rule], t_ms, "sensed values")
        ack = int(fault_ack or 0)
        edge = ack == 1 and self._ack == 0
        self._ack = ack
        if not self.code:
            return 0
        gone = self._absent_s(t_ms) >= ACK_CAUSE_ABSENT_S - 1e-9
        if not self.latch and gone:
            logger.warning("%s cleared on its own at %.1f ms (no-latch)", _NAMES[self.code], t_ms)
            self.code = 0
        elif edge and gone and ack_allowed(cadence_rpm or 0.0, pedal_torque_nm or 0.0):
            logger.warning("FaultAck at %.1f ms: %s released", t_ms, _NAMES[self.code])
            self.code = 0
            self.released += 1
        elif edge:
            logger.info("FaultAck at %.1f ms ignored (cause gone %s, crank still %s)", t_ms,
                        gone, ack_allowed(cadence_rpm or 0.0, pedal_torque_nm or 0.0))
        return self.code
