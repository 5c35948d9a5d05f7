"""The reference controller's frames through a binding: clock in, command and status out.

:class:`ControllerWire` turns the bound clock frame into canonical values (RunState and
TimeMode codes of :mod:`hil.controller.core`, SimTime in ms, the alive counter) and a
:class:`~hil.controller.core.Command` and the status values into the signals of the
bound command and status messages: enum states take their raw values from the DBC's
value tables, the current request goes out in its signal's unit (or as a torque
request, ``nm_per_a`` times the current), and a signal the binding does not name is
sent as 0 (clamped to its DBC range). With the bench's own binding the frames are the
ICD's ``BENCH_Clock``, ``MCU_Command`` and ``MCU_Status``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from hil.binding import Binding, FieldBinding
from hil.codec import Codec
from hil.controller.core import Command, ControllerCore
from hil.dbcattrs import unbound_defaults
from hil.errors import ConfigError
from hil.icdmap import (
    ASSIST_STATES,
    FAULT_CODES,
    FAULT_CODES_1_1,
    RUN_STATES,
    SUPERVISED,
    TIME_MODES,
)


@dataclass(frozen=True, slots=True)
class ClockValues:
    run_state: int  # index in hil.icdmap.RUN_STATES (-1: a raw value the table lacks)
    sim_time_ms: int
    time_mode: int  # index in hil.icdmap.TIME_MODES (-1: unknown)
    counter: int


def _codes(field: FieldBinding, names: tuple[str, ...]) -> dict[int, int]:
    """Raw value -> canonical code (the state's index in ``names``)."""
    return {raw: names.index(state) for state, raw in (field.values or {}).items()}


class ControllerWire:
    """Encode and decode the controller's side of a binding (see the module docstring)."""

    def __init__(self, binding: Binding, codec: Codec) -> None:
        self.binding = binding
        icd = binding.icd
        # None: no clock frame; the controller runs REALTIME on its own timer
        self.clock_message = binding.clock_message
        self.command_message = binding.command_message
        self.status_message = binding.status_message
        self.sensor_messages = tuple(m.name for m in icd.messages(SUPERVISED))
        clock = binding.clock or {}
        self._run_state = clock.get("run_state")
        self._time_mode = clock.get("time_mode")
        self._sim_time = clock.get("sim_time")
        self._run_codes = _codes(self._run_state, RUN_STATES) if self._run_state else {}
        self._mode_codes = _codes(self._time_mode, TIME_MODES) if self._time_mode else {}
        self._counter = icd.clock_counter_signal or ""
        self._command = binding.command
        self._status = binding.status
        self._nm_per_a = binding.nm_per_a
        self._command_fill = self._filler(codec, self.command_message, binding.command)
        self._status_fill = self._filler(codec, self.status_message, binding.status)

    @staticmethod
    def _filler(codec: Codec, message: str, fields: Mapping[str, FieldBinding]
                ) -> dict[str, float]:
        prot = codec.protection(message)
        skip = {prot.crc_signal, prot.counter_signal} | {f.signal for f in fields.values()}
        return unbound_defaults(codec.db.get_message_by_name(message), skip)

    # ------------------------------------------------------------------ receive
    def clock(self, signals: Mapping[str, float]) -> ClockValues:
        """The canonical content of a decoded clock frame."""
        if self._run_state is None or self._sim_time is None or self._time_mode is None:
            raise ConfigError(f"binding {self.binding.path} has no [clock]")
        return ClockValues(
            run_state=self._run_codes.get(int(signals[self._run_state.signal]), -1),
            sim_time_ms=round(self._sim_time.from_signal(float(signals[self._sim_time.signal]))),
            time_mode=self._mode_codes.get(int(signals[self._time_mode.signal]), -1),
            counter=int(signals[self._counter]))

    # ----------------------------------------------------------------- transmit
    def _put(self, out: dict[str, float], role: str, value: float) -> None:
        field = self._command.get(role) or self._status.get(role)
        if field is not None:
            out[field.signal] = field.to_signal(value)

    def command(self, cmd: Command) -> dict[str, float]:
        """The command message's signals (without E2E fields) for one step's command."""
        out = dict(self._command_fill)
        state = self._command["assist_state"]
        out[state.signal] = float((state.values or {})[ASSIST_STATES[cmd.assist_state]])
        if self._nm_per_a is None:
            self._put(out, "current_request", cmd.iq_request_a)
        else:
            self._put(out, "torque_request", cmd.iq_request_a * self._nm_per_a)
        self._put(out, "clock_echo", float(cmd.clock_echo))
        self._put(out, "assist_torque", cmd.assist_torque_nm)
        self._put(out, "derate_factor", cmd.derate_factor)
        return out

    def status(self, core: ControllerCore) -> dict[str, float]:
        """The status message's signals (without E2E fields)."""
        out = dict(self._status_fill)
        fault = self._status["fault_code"]
        values = fault.values or {}
        # a 1.1 code on a 1.0 DBC (no value for it) is sent as INTERNAL
        name = (FAULT_CODES + FAULT_CODES_1_1)[core.fault_code]
        out[fault.signal] = float(values.get(name, values["INTERNAL"]))
        self._put(out, "speed_estimate", core.values.speed_kmh)
        self._put(out, "firmware_version", float(core.options.firmware_version))
        return out
