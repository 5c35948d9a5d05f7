"""The ICD 1.1 plausibility rules, as icd.md states them: conditions on sensed values.

- SPEED_PLAUSIBILITY: WheelSpeed more than 3 km/h below the speed implied by MotorSpeed
  (motor and wheel geared 2.5:1, no clutch) for more than 1 s;
- TORQUE_PLAUSIBILITY: PedalTorque above 5 Nm for more than 3 s while Cadence is 0 and
  WheelSpeed is above 5 km/h.

Both latch (with SIGNAL_INVALID) until a FaultAck rising edge arrives with the cause absent
for at least 0.5 s, Cadence 0 and PedalTorque below 5 Nm. Here are only the conditions and
their numbers; the reference controller (:mod:`hil.controller.latch`) times and latches
them on what it receives, the bench (:mod:`hil.gates.injection`, "by rule") on what it sent.

The speed implied by MotorSpeed needs the wheel's radius, which the ICD does not carry: it
is the bike's calibration, :data:`WHEEL_RADIUS_M` (the twin's, ``plant/params.py``).
"""

from __future__ import annotations

import math

MOTOR_REDUCTION = 2.5  # icd.md 1.1: motor to wheel
WHEEL_RADIUS_M = 0.29  # the bike's calibration (plant/params.py wheel_radius_m)
SPEED_MARGIN_KMH = 3.0
SPEED_HOLD_S = 1.0
TORQUE_MIN_NM = 5.0
TORQUE_HOLD_S = 3.0
TORQUE_SPEED_MIN_KMH = 5.0
ACK_CAUSE_ABSENT_S = 0.5
ACK_TORQUE_MAX_NM = 5.0

SPEED_PLAUSIBILITY, TORQUE_PLAUSIBILITY = "SPEED_PLAUSIBILITY", "TORQUE_PLAUSIBILITY"
HOLD_S = {SPEED_PLAUSIBILITY: SPEED_HOLD_S, TORQUE_PLAUSIBILITY: TORQUE_HOLD_S}


def implied_wheel_kmh(motor_rpm: float) -> float:
    """The road speed the motor shaft's speed implies (geared, no clutch, no slip)."""
    return abs(motor_rpm) * 2.0 * math.pi / 60.0 / MOTOR_REDUCTION * WHEEL_RADIUS_M * 3.6


def speed_implausible(wheel_kmh: float, motor_rpm: float) -> bool:
    return wheel_kmh < implied_wheel_kmh(motor_rpm) - SPEED_MARGIN_KMH


def torque_implausible(pedal_torque_nm: float, cadence_rpm: float, wheel_kmh: float) -> bool:
    return (pedal_torque_nm > TORQUE_MIN_NM and cadence_rpm == 0.0
            and wheel_kmh > TORQUE_SPEED_MIN_KMH)


def ack_allowed(cadence_rpm: float, pedal_torque_nm: float) -> bool:
    """The rider side of a valid FaultAck: the crank still, no push on it."""
    return cadence_rpm == 0.0 and pedal_torque_nm < ACK_TORQUE_MAX_NM


class RuleTimer:
    """When each plausibility rule's condition has held long enough (icd.md's "for more
    than"), fed the sensed values in time order; and when its cause went away."""

    def __init__(self) -> None:
        self.since: dict[str, float | None] = {SPEED_PLAUSIBILITY: None, TORQUE_PLAUSIBILITY: None}
        self.absent_since: dict[str, float | None] = {SPEED_PLAUSIBILITY: 0.0,
                                                      TORQUE_PLAUSIBILITY: 0.0}

    def update(self, t_s: float, wheel_kmh: float, motor_rpm: float | None,
               pedal_torque_nm: float | None, cadence_rpm: float | None) -> list[str]:
        """The rules whose condition has held for more than their time at ``t_s``."""
        held = {
            SPEED_PLAUSIBILITY: motor_rpm is not None and speed_implausible(wheel_kmh,
                                                                            motor_rpm),
            TORQUE_PLAUSIBILITY: (pedal_torque_nm is not None and cadence_rpm is not None
                                  and torque_implausible(pedal_torque_nm, cadence_rpm,
                                                         wheel_kmh)),
        }
        fired = []
        for rule, now in held.items():
            if now:
                self.absent_since[rule] = None
                if self.since[rule] is None:
                    self.since[rule] = t_s
                start = self.since[rule]
                assert start is not None
                if t_s - start > HOLD_S[rule] + 1e-9:  # "for more than"
                    fired.append(rule)
            else:
                self.since[rule] = None
                if self.absent_since[rule] is None:
                    self.absent_since[rule] = t_s
        return fired

    def absent_for(self, rule: str, t_s: float) -> float:
        """How long ``rule``'s condition has been false at ``t_s`` (0 while it holds)."""
        since = self.absent_since[rule]
        return 0.0 if since is None else t_s - since
