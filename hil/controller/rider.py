"""What the reference controller knows of the rider's HMI (ICD 1.1 ``BENCH_HMI``), and
the law's rider inputs made of it.

The frame's fields come through the binding's ``[hmi]`` table (enums by the DBC's value
tables). Until a valid HMI frame arrives, or on a bench without one (ICD 1.0), the
rider is a 1.0 rider: SystemEnable 1, TOUR, no walk assist, no brake, profile EU.
The profile is read while RunState is IDLE and ignored while RUNNING (icd.md 1.1):
:meth:`HmiView.law_params` gives the law its cutoff from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from control.law import LEVEL_GAINS, LawParams, RiderInputs
from hil.binding import Binding
from hil.profiles import profile

EU_CUTOFF_KMH = 25.0  # LawParams' cutoff is the EU one; a profile moves it (and the fade)


@dataclasses.dataclass(slots=True)
class HmiView:
    """The newest valid HMI frame's rider commands."""

    assist_level: str = "TOUR"
    system_enable: int = 1
    walk_assist: int = 0
    brake_lever: int = 0
    fault_ack: int | None = None
    profile: str = "EU"  # as read while IDLE

    def gain(self) -> float:
        """The assist level's gain; 0 while the system is switched off."""
        return LEVEL_GAINS[self.assist_level] if self.system_enable else 0.0

    def rider(self, cadence_rpm: float | None, motor_rpm: float | None) -> RiderInputs:
        """The law's rider inputs (a binding without cadence: the crank taken as turning)."""
        return RiderInputs(cadence_rpm=60.0 if cadence_rpm is None else cadence_rpm,
                           motor_rpm=0.0 if motor_rpm is None else motor_rpm,
                           level_gain=self.gain(), walk=float(self.walk_assist),
                           brake=float(self.brake_lever))

    def law_params(self, base: LawParams, *, ceiling: bool = True) -> LawParams:
        """``base`` for the profile read: its cutoff speed (a late-cutoff variant keeps its
        offset from the EU cutoff), the fade start the same distance below it, and the JP
        assist-ratio ceiling (``ceiling`` False: not, the ``eu-ratio-in-jp`` variant)."""
        p = profile(self.profile)
        shift = p.cutoff_kmh - EU_CUTOFF_KMH
        return dataclasses.replace(base, cutoff_kmh=base.cutoff_kmh + shift,
                                   fade_start_kmh=base.fade_start_kmh + shift,
                                   ratio_ceiling=ceiling and p.ratio_ceiling)


class HmiReader:
    """Turns a decoded HMI frame into :class:`HmiView` (the roles the binding names)."""

    def __init__(self, binding: Binding) -> None:
        self.message = binding.icd.hmi.name if binding.icd.hmi is not None else None
        self._fields = dict(binding.hmi or {})
        self._names = {role: {raw: name for name, raw in f.values.items()}
                       for role, f in self._fields.items() if f.values is not None}

    def apply(self, view: HmiView, signals: Mapping[str, float], *, idle: bool) -> None:
        for role, f in self._fields.items():
            raw = signals.get(f.signal)
            if raw is None:
                continue
            names = self._names.get(role)
            if names is not None:
                name = names.get(int(raw))
                if name is None or (role == "profile" and not idle):
                    continue
                setattr(view, role, name)
            else:
                setattr(view, role, round(f.from_signal(float(raw))))
