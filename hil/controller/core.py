"""The reference controller's logic: decoded frames in, one command per control step out.

No bus and no clock here: :mod:`hil.controller.runtime` feeds decoded frames
and calls :meth:`ControllerCore.step` once per control period with the time
base of the current mode. Per step:

    speed_kmh   = WheelSpeed of the newest valid BENCH_Wheel         (km/h)
    torque_nm   = PedalTorque of the newest valid BENCH_Pedal        (Nm, rider, at the crank)
    case_temp_k = MotorCaseTemp of the newest valid BENCH_Motor + 273.15   (degC -> K)
    rider       = cadence, motor speed (BENCH_Pedal, BENCH_Motor) and the newest valid
                  BENCH_HMI's level, SystemEnable, WalkAssist, BrakeLever (ICD 1.1;
                  hil.controller.rider), the profile read while IDLE
    law         = control.law.step(params_of_profile, state, speed_kmh, torque_nm,
                                   case_temp_k, control.scalar, rider)
                  (control.scalar: NumPy's answers for one value at a time, at Python's speed)

(those signal names and units are the default binding's: with ``--binding`` the law's
inputs come from the signals the binding names, converted to these units; see
:func:`readouts`; :mod:`hil.controller.wire` turns the command into the bound frames).

RunState IDLE or PAUSED: AssistState INIT, IqRequest 0 (the law is not stepped).
RUNNING: the law's command, unless the sensor monitor reports a fault; then
AssistState FAULT and IqRequest 0 (the law keeps running on the held values so
its cutoff latch follows the speed).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field

from control import law, scalar
from control.scalar import f64
from hil.binding import Binding
from hil.binding import default as default_binding
from hil.controller.faults import ControllerOptions
from hil.controller.latch import LatchedFaults
from hil.controller.rider import HmiReader, HmiView
from hil.controller.sensors import (
    FAULT_E2E_ERROR,
    FAULT_HMI_TIMEOUT,
    FAULT_NONE,
    SensorMonitor,
)
from hil.errors import ConfigError
from hil.icdmap import SUPERVISED
from hil.units import ZERO_C_K, conversion

logger = logging.getLogger(__name__)

HMI_TIMEOUT_CYCLES = 5  # icd.md 1.1: BENCH_HMI (20 ms) missing for more than 100 ms
RUN_IDLE = 0
RUN_RUNNING = 1
RUN_PAUSED = 2
RUN_STOPPED = 3


# Errors of a sensor frame that make it untrustworthy (the ICD's "bad CRC or stale counter":
# an alive counter that does not advance by exactly 1, faults.md's counter kinds).
E2E_ERRORS = frozenset({"BAD_CRC", "REPEATED_COUNTER", "SKIPPED_COUNTER", "WRONG_DLC"})


@dataclass(frozen=True)
class Command:
    """One control step's command, in the law's terms (:mod:`hil.controller.wire` encodes it)."""

    assist_state: int  # control.law's ASSIST_* (the canonical codes of hil.icdmap)
    iq_request_a: float
    assist_torque_nm: float
    derate_factor: float
    clock_echo: int


@dataclass
class SensorValues:
    """The newest valid sensor values (held while a sensor is missing); None: not bound."""

    speed_kmh: float = 0.0
    pedal_torque_nm: float = 0.0
    case_temp_k: float = 25.0 + ZERO_C_K
    motor_rpm: float | None = None  # the plausibility rules' inputs (ICD 1.1)
    cadence_rpm: float | None = None
    fault_ack: int | None = None  # BENCH_HMI.FaultAck


@dataclass
class FrameCounts:
    """What the controller received, for its exit log line and for tests."""

    frames: int = 0
    bad: dict[str, int] = field(default_factory=dict)

    def count_errors(self, errors: tuple[str, ...]) -> None:
        for name in errors:
            self.bad[name] = self.bad.get(name, 0) + 1


@dataclass(frozen=True)
class Readout:
    """A sensed value the law reads: ``signal value * scale + offset``, in the law's unit."""

    attribute: str  # the SensorValues field
    message: str
    signal: str
    scale: float
    offset: float


LAW_INPUTS = (("speed_kmh", "wheel_speed", "km/h"), ("pedal_torque_nm", "pedal_torque", "Nm"),
              ("case_temp_k", "case_temp", "K"))
"""(SensorValues field, binding quantity, the law's unit) of every value the law reads."""
RULE_INPUTS = (("motor_rpm", "motor_speed", "rpm"), ("cadence_rpm", "cadence", "rpm"))
"""... and of the plausibility rules' other inputs (ICD 1.1; read where the binding has
them in a supervised message)."""


def supervised_messages(binding: Binding) -> tuple[str, ...]:
    """The bench's sensor messages sent every control period: what the controller supervises."""
    return tuple(m.name for m in binding.icd.messages(SUPERVISED))


def readouts(binding: Binding) -> tuple[Readout, ...]:
    """Where a binding puts the law's inputs, and the conversion to the law's units.

    The reference controller reads the same binding as the bench (``--binding``), so it
    speaks any DBC the bench can be bound to. It supervises the bench's sensor messages
    sent every control period (the binding's ``supervised`` role), so the law's inputs
    must be in one of them.
    """
    supervised = supervised_messages(binding)
    bound = {s.quantity: s for s in binding.sensors}
    out = []
    for attribute, quantity, unit in LAW_INPUTS:
        s = bound.get(quantity)
        if s is None:
            raise ConfigError(f"binding {binding.path}: sensors.{quantity}: the reference "
                              "controller needs it")
        if s.message not in supervised:
            raise ConfigError(f"binding {binding.path}: sensors.{quantity}: the reference "
                              f"controller supervises {', '.join(supervised)}, not "
                              f"{s.message}")
        scale, offset = conversion(s.unit, unit)
        out.append(Readout(attribute, s.message, s.signal, scale, offset))
    for attribute, quantity, unit in RULE_INPUTS:
        s = bound.get(quantity)
        if s is not None and s.message in supervised:
            scale, offset = conversion(s.unit, unit)
            out.append(Readout(attribute, s.message, s.signal, scale, offset))
    return tuple(out)


class ControllerCore:
    """Sensor supervision plus the shared assist law, one step per control period."""

    def __init__(self, options: ControllerOptions, *, sensor_cycle_ms: float = 10.0,
                 binding: Binding | None = None) -> None:
        self.options = options
        bound = binding if binding is not None else default_binding()
        self.sensor_messages = supervised_messages(bound)
        self.inputs = readouts(bound)
        self._inputs: dict[str, list[Readout]] = {}
        for r in self.inputs:
            self._inputs.setdefault(r.message, []).append(r)
        self.monitor = SensorMonitor(self.sensor_messages, cycle_ms=sensor_cycle_ms,
                                     timeout_ms=options.sensor_timeout_ms,
                                     recovery_ms=options.sensor_recovery_ms,
                                     ignore_timeout=options.ignore_sensor_timeout)
        # ICD 1.1: the HMI frame is supervised too (its own timeout), and its FaultAck read
        self.hmi_message = bound.icd.hmi.name if bound.icd.hmi is not None else None
        ack = (bound.hmi or {}).get("fault_ack")
        self._ack_signal = ack.signal if ack is not None else None
        self.hmi_reader = HmiReader(bound)
        self.hmi = HmiView()
        self.law_params = options.law  # for the profile read while IDLE
        self._idle = True
        if bound.icd.hmi is not None:
            self.monitor.add(bound.icd.hmi.name, cycle_ms=float(bound.icd.hmi.cycle_ms),
                             timeout_ms=HMI_TIMEOUT_CYCLES * bound.icd.hmi.cycle_ms,
                             code=FAULT_HMI_TIMEOUT)
        # every bench frame but the clock is looked at (an invalid value in any -> latched)
        self.accepted = frozenset(m.name for m in bound.icd.sensors)
        self.latched = LatchedFaults(plausibility=options.plausibility, latch=options.latch)
        self._e2e_errors = E2E_ERRORS - options.e2e_ignored
        self.values = SensorValues()
        self.law_state = law.initial_state(scalar)
        self.counts = FrameCounts()
        self._pending: list[tuple[str, dict[str, float] | None, tuple[str, ...], float | None]] = []
        self.last_command: Command | None = None

    def on_sensor(
        self,
        message: str,
        signals: Mapping[str, float] | None,
        errors: tuple[str, ...],
        stamp_ms: float | None = None,
    ) -> None:
        """Queue a decoded sensor frame (one of ``sensor_messages``) until the next step.

        ``stamp_ms`` is its arrival time on the controller's time base, or None
        to stamp it with the time of the step that consumes it (clock-slaved modes).
        """
        if message not in self.accepted:
            raise ValueError(f"{message!r} is not a bench sensor message")
        self.counts.frames += 1
        self.counts.count_errors(errors)
        self._pending.append((message, dict(signals) if signals is not None else None,
                              errors, stamp_ms))

    def _commit(self, now_ms: float) -> None:
        if not self.monitor.started:
            self.monitor.start(now_ms)
        for message, signals, errors, stamp_ms in self._pending:
            t_ms = now_ms if stamp_ms is None else stamp_ms
            supervised = message in self.sensor_messages
            bad = self._e2e_errors.intersection(errors)
            if bad:  # the ICD's E2E rule is the 10 ms sensors'; a bad HMI frame is no frame
                if supervised:
                    self.monitor.e2e_error(message, t_ms, "/".join(sorted(bad)))
                continue
            if signals is not None and "OUT_OF_RANGE" in errors:
                # in range but for the reserved invalid raw value (ICD 1.1): SIGNAL_INVALID
                self.latched.invalid_frame(t_ms, message)
                continue
            if signals is None:
                logger.debug("sensor %s ignored: not decodable (%s)", message, errors)
                continue
            if supervised or message == self.hmi_message:
                self.monitor.valid_frame(message, t_ms)
            if not errors:
                self.latched.valid_frame(t_ms, message)
            self._apply(message, signals)
        self._pending.clear()

    def _apply(self, message: str, signals: Mapping[str, float]) -> None:
        for r in self._inputs.get(message, ()):
            setattr(self.values, r.attribute, float(signals[r.signal]) * r.scale + r.offset)
        if message == self.hmi_message:
            self.hmi_reader.apply(self.hmi, signals, idle=self._idle)
            if self._ack_signal is not None:
                self.values.fault_ack = int(signals[self._ack_signal])

    def rebase(self, now_ms: float) -> None:
        """The time base changed (a switch between REALTIME and a clock-slaved mode).

        Supervision restarts at ``now_ms`` (a fault stays until a full recovery)
        and queued frames are stamped with the next step's time.
        """
        if self.monitor.started:
            self.monitor.start(now_ms)
        self._pending = [(m, s, e, None) for m, s, e, _ in self._pending]

    @property
    def fault_code(self) -> int:
        """A latched fault's code outranks a comms fault's (ICD 1.1)."""
        return self.latched.code or self.monitor.fault_code

    def step(self, now_ms: float, run_state: int, clock_echo: int) -> Command:
        """One control period at ``now_ms``: consume queued frames, supervise, command."""
        self._idle = run_state != RUN_RUNNING
        self._commit(now_ms)
        if self._idle:
            self.law_params = self.hmi.law_params(self.options.law,
                                                  ceiling=self.options.ratio_ceiling)
        v = self.values
        comms = self.monitor.evaluate(now_ms)
        latched = (self.latched.update(now_ms, v.speed_kmh, v.motor_rpm, v.pedal_torque_nm,
                                       v.cadence_rpm, v.fault_ack)
                   if run_state == RUN_RUNNING else self.latched.code)
        fault = latched or comms
        if run_state == RUN_RUNNING:
            # one value at a time: control.scalar gives NumPy's answers at Python's speed
            self.law_state, out = law.step(self.law_params, self.law_state, f64(v.speed_kmh),
                                           f64(v.pedal_torque_nm), f64(v.case_temp_k), scalar,
                                           self.hmi.rider(v.cadence_rpm, v.motor_rpm))
            derate = float(out.derate_factor)
            if fault != FAULT_NONE:
                cmd = Command(law.ASSIST_FAULT, 0.0, 0.0, derate, clock_echo)
            else:
                cmd = Command(int(out.assist_state), float(out.iq_request_a),
                              float(out.assist_torque_nm), derate, clock_echo)
        else:
            derate = float(law.derate_factor(self.law_params, f64(v.case_temp_k), scalar))
            cmd = Command(law.ASSIST_INIT, 0.0, 0.0, derate, clock_echo)
        self.last_command = cmd
        return cmd


__all__ = [
    "E2E_ERRORS",
    "FAULT_E2E_ERROR",
    "RUN_IDLE",
    "RUN_PAUSED",
    "RUN_RUNNING",
    "RUN_STOPPED",
    "Command",
    "ControllerCore",
]
