"""The market profiles of legal.md: the numbers an EPAC drive's rules take per market.

A scenario names its profile (``profile = "EU"``, the default); the bench sends it in
``BENCH_HMI.Profile`` and resolves the legal thresholds from it: the cutoff speed (the
plant's crossing localisation, ``cutoff_command``, ``cutoff_torque``,
``reengage_hysteresis`` and the legal gates), the speed by which the no-load level is
owed (``cutoff_tolerance``), the walk-assist limit and, for Japan, the assist-ratio
ceiling. These are the bench's own reading of the rules; the reference controller has
its own (``control.law``), since a bench that borrowed the controller's would check
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.errors import ConfigError
from hil.icdmap import PROFILES

MPH_KMH = 1.609344


@dataclass(frozen=True, slots=True)
class Profile:
    """One market's numbers (legal.md's table), speeds in km/h."""

    name: str
    cutoff_kmh: float
    tolerance_kmh: float  # the no-load level is owed by this speed on a ramp through the cutoff
    walk_max_kmh: float = 6.0
    ratio_ceiling: bool = False  # JP: the assist-ratio ceiling applies

    def ceiling(self, speed_kmh: float) -> float | None:
        """The assist-ratio ceiling at ``speed_kmh`` (None: the market has none)."""
        if not self.ratio_ceiling:
            return None
        return jp_ratio_ceiling(speed_kmh)


def jp_ratio_ceiling(speed_kmh: float) -> float:
    """Japan (Road Traffic Act enforcement regulation art. 1-3): motor / rider power at most
    2 below 10 km/h, 2 - (v - 10) / 7 from 10 to 24 km/h, 0 from 24 km/h."""
    if speed_kmh < 10.0:
        return 2.0
    return max(0.0, 2.0 - (speed_kmh - 10.0) / 7.0)


_US_MARGIN_KMH = 0.5  # the bench's measurement margin (the US and JP rules give none)
_PROFILES = {
    "EU": Profile("EU", 25.0, 27.5),  # EN 15194 4.2.11: +10 %
    "US1": Profile("US1", round(20.0 * MPH_KMH, 2), round(20.0 * MPH_KMH, 2) + _US_MARGIN_KMH),
    "US3": Profile("US3", round(28.0 * MPH_KMH, 2), round(28.0 * MPH_KMH, 2) + _US_MARGIN_KMH),
    "JP": Profile("JP", 24.0, 24.0 + _US_MARGIN_KMH, ratio_ceiling=True),
}
assert tuple(_PROFILES) == PROFILES


def profile(name: str) -> Profile:
    """The profile called ``name`` (one of :data:`hil.icdmap.PROFILES`)."""
    try:
        return _PROFILES[name]
    except KeyError:
        raise ConfigError(f"profile {name!r} is not one of {', '.join(PROFILES)}") from None
