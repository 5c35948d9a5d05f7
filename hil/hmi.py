"""The rider's HMI the bench emulates (ICD 1.1 ``BENCH_HMI``): its state and its frame.

The display and handlebar remote of an e-bike tell the drive what the rider
wants: the system switched on, an assist level, walk assist held, a fault
acknowledged, a brake lever with a cut-off switch pulled, and the market
profile the drive is configured for. The bench sends that state in every run
(ICD 1.1: SystemEnable 1, AssistLevel TOUR and the scenario's profile unless
the scenario says otherwise), every ``GenMsgCycleTime`` of the HMI message
(20 ms), so a 1.0 controller that ignores the frame passes every 1.0 scenario.

:class:`HmiState` is the state (a scenario's ``profile`` and ``[hmi]`` table set
it); :class:`HmiSignals` turns it into the frame's physical signal values
through the binding's ``[hmi]`` table (enum raw values from the DBC's value
tables; a signal of the message the binding does not name is sent as 0,
clamped to its range).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.errors import DbcError
from hil.icdmap import ASSIST_LEVELS, PROFILES

if TYPE_CHECKING:  # the state is read by the scenario loader, which stays light
    from hil.binding import Binding, FieldBinding
    from hil.codec import Codec


@dataclass(frozen=True, slots=True)
class HmiState:
    """What the rider's HMI says (ICD 1.1 defaults)."""

    assist_level: str = "TOUR"  # one of hil.icdmap.ASSIST_LEVELS
    system_enable: int = 1
    walk_assist: int = 0
    fault_ack: int = 0
    brake_lever: int = 0
    profile: str = "EU"  # one of hil.icdmap.PROFILES

    def __post_init__(self) -> None:
        if self.assist_level not in ASSIST_LEVELS:
            raise ValueError(f"assist level {self.assist_level!r} is not one of "
                             f"{', '.join(ASSIST_LEVELS)}")
        if self.profile not in PROFILES:
            raise ValueError(f"profile {self.profile!r} is not one of {', '.join(PROFILES)}")
        for name in ("system_enable", "walk_assist", "fault_ack", "brake_lever"):
            if getattr(self, name) not in (0, 1):
                raise ValueError(f"{name} must be 0 or 1, got {getattr(self, name)!r}")


class HmiSignals:
    """The HMI frame's physical signal values for an :class:`HmiState` (see the module doc)."""

    def __init__(self, codec: Codec, binding: Binding) -> None:
        from hil.dbcattrs import unbound_defaults

        if binding.hmi is None or binding.hmi_message is None:
            raise DbcError(f"binding {binding.path} has no [hmi]")
        self.message = binding.hmi_message
        self._fields: dict[str, FieldBinding] = dict(binding.hmi)
        prot = codec.protection(self.message)
        skip = {prot.crc_signal, prot.counter_signal} | {f.signal for f in self._fields.values()}
        self._filler = unbound_defaults(codec.db.get_message_by_name(self.message), skip)

    def signals(self, state: HmiState) -> dict[str, float]:
        out = dict(self._filler)
        for role, f in self._fields.items():
            value = getattr(state, role)
            if f.values is not None:  # an enum: the DBC's raw value of the state's name
                out[f.signal] = float(f.values[value])
            else:
                out[f.signal] = float(f.to_signal(float(value)))
        return out
