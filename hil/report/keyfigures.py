"""Each gate's requirement in words and its one key figure against its threshold.

The report's gate table leads every row with what the gate demands of the
controller (or of the bench) and the single figure that decides it, compared
with its threshold, with the margin left: ``cutoff latency 3.4 ms <= 30 ms,
margin 26.6 ms``. The raw figures stay in the summary and fold away under the
row. :func:`key_line` reads a gate's entry of ``summary.json`` (its figures and
its thresholds in force), so old summaries and other gates' rows simply get
no key line.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

REQUIREMENTS: dict[str, str] = {
    "cutoff_command": "Assist current is commanded to zero within the latency limit once the "
                      "speed passes the 25 km/h cutoff.",
    "cutoff_torque": "After the cutoff, the motor torque settles below the no-load level and "
                     "stays there.",
    "reengage_hysteresis": "Assist re-engages only below the cutoff minus the hysteresis, and "
                           "does not toggle at the cutoff.",
    "current_cap": "The q-axis current never exceeds the assist cap (12 Nm / Kt).",
    "derating": "Once the case is above the derating start, the current follows the thermal "
                "derating envelope.",
    "winding_limit": "The motor winding stays below its temperature limit.",
    "sensor_timeout_reaction": "A sensor frame missing past the timeout makes the controller "
                               "drop assist (FAULT) within the reaction time.",
    "fault_reaction": "Each injected fault owed a reaction makes the controller drop assist "
                      "(FAULT, IqRequest 0) in time, with the right FaultCode, and recover "
                      "only after the valid frames it owes.",
    "fault_tolerance": "Each injected disturbance owed tolerance leaves the controller "
                       "assisting: no FAULT, no FaultCode.",
    "fault_latch": "A latched fault (invalid value, implausible sensor) holds the drive at "
                   "no-load until the rider acknowledges it, even once the cause is gone.",
    "run_on": "Each time the rider stops pedalling with assist on, the motor is at no-load "
              "within the run-on distance (EN 15194 4.2.13.1 b, c).",
    "brake_cutoff": "With brake cut-off switches, each pull of a brake lever takes the motor "
                    "to no-load within the response time (EN 15194 4.2.13.1 c).",
    "pedal_only_assist": "No motor torque above no-load while the rider does not pedal "
                         "forward, outside a run-on and walk assist (EN 15194 4.2.13.1 a).",
    "activation": "No motor torque above no-load while the system is switched off or at "
                  "assist level OFF (EN 15194 4.2.13.1 f).",
    "walk_assist": "Walk assist drives the bike no faster than the walk limit and stops "
                   "when released (EN 15194 4.2.12: 6 km/h).",
    "cutoff_tolerance": "On a ramp through the market's cutoff, the motor is at no-load by "
                        "the tolerance speed (EN 15194 4.2.11: 27.5 km/h in the EU).",
    "assist_ratio": "In Japan, the motor's energy at the wheel over the rider's at the crank "
                    "stays under the ceiling for the speed (2 below 10 km/h, 0 from 24).",
    "e2e_integrity": "Every controller frame carries a good CRC, a fresh counter and the right "
                     "length.",
    "command_timing": "The controller answers every control period, on time.",
    "energy_audit": "The plant's energy audit closes (the twin itself is sound).",
    "bench_health": "The bench kept its own schedule and lost no frame (else the run is "
                    "INCONCLUSIVE, never a controller FAIL).",
}


@dataclass(frozen=True, slots=True)
class KeyLine:
    """One figure against its threshold: ``label value op limit, margin m``."""

    label: str
    value: float
    op: str  # "<=" or ">="
    limit: float
    unit: str = ""
    digits: int = 3  # significant digits shown

    @property
    def margin(self) -> float:
        return self.limit - self.value if self.op == "<=" else self.value - self.limit

    def text(self) -> str:
        # enough digits that the value and the limit print in their true order
        digits = self.digits
        while digits < 12 and self.value != self.limit and \
                f"{self.value:.{digits}g}" == f"{self.limit:.{digits}g}":
            digits += 1

        def fmt(x: float) -> str:
            text = f"{x:.{digits}g}"
            return f"{text} {self.unit}" if self.unit else text

        m = self.margin
        if m >= 0:
            tail = f"margin {fmt(m)}"
        else:
            tail = f"{'over' if self.op == '<=' else 'short'} by {fmt(-m)}"
        return f"{self.label} {fmt(self.value)} {self.op} {fmt(self.limit)}, {tail}"


def _num(d: Mapping[str, Any], key: str) -> float | None:
    v = d.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _line(label: str, value: float | None, op: str, limit: float | None, unit: str = "",
          scale: float = 1.0) -> KeyLine | None:
    if value is None or limit is None:
        return None
    return KeyLine(label, value * scale, op, limit * scale, unit)


def _worst(*lines: KeyLine | None) -> KeyLine | None:
    """The first line that fails its threshold, else the first one (the main figure)."""
    present = [x for x in lines if x is not None]
    failing = [x for x in present if x.margin < 0]
    chosen = failing or present
    return chosen[0] if chosen else None


def _bench(f: Mapping[str, Any], th: Mapping[str, Any]) -> KeyLine | None:
    lateness = _line("frame lateness p99", _num(f.get("lateness_us") or {}, "p99"), "<=",
                     _num(th, "lateness_p99_max_us"), "us") if f.get("lateness_judged") else None
    return _worst(lateness,
                  _line("overruns", _num(f, "overruns"), "<=", _num(th, "max_overruns")),
                  _line("frames dropped", _num(f, "frames_dropped"), "<=",
                        _num(th, "max_frames_dropped")))


E2E_KINDS = (("bad_crc", "bad CRCs"), ("repeated_counter", "repeated counters"),
             ("skipped_counter", "skipped counters"), ("wrong_dlc", "wrong lengths"))


def _e2e(f: Mapping[str, Any], th: Mapping[str, Any]) -> KeyLine | None:
    lines = [_line(label, _num(f, key), "<=", _num(th, f"max_{key}"))
             for key, label in E2E_KINDS]
    present = [x for x in lines if x is not None]
    if not present:
        return None
    return min(present, key=lambda x: x.margin)  # the kind nearest (or past) its limit


def _timing(f: Mapping[str, Any], th: Mapping[str, Any]) -> KeyLine | None:
    return _worst(_line("periods in tolerance", _num(f, "in_tolerance_fraction"), ">=",
                        _num(th, "min_in_tolerance_fraction"), "%", 100.0),
                  _line("longest gap", _num(f, "max_gap_s"), "<=", _num(th, "max_gap_s"),
                        "ms", 1e3))


_KEYS: dict[str, Callable[[Mapping[str, Any], Mapping[str, Any]], KeyLine | None]] = {
    "cutoff_command": lambda f, th: _line("cutoff latency", _num(f, "worst_latency_s"), "<=",
                                          _num(th, "latency_max_s"), "ms", 1e3),
    "cutoff_torque": lambda f, th: _line("torque after settling",
                                         _num(f, "worst_after_settle_nm"), "<=",
                                         _num(th, "torque_max_nm"), "Nm"),
    "reengage_hysteresis": lambda f, th: _line(
        "toggles per crossing", _num(f, "max_toggles_per_crossing_seen"), "<=",
        _num(th, "max_toggles_per_crossing")),
    "current_cap": lambda f, th: _line("peak |iq|", _num(f, "peak_iq_abs_a"), "<=",
                                       _num(f, "limit_a"), "A"),
    "derating": lambda f, th: _line("worst excess over the envelope",
                                    _num(f, "worst_envelope_excess_a"), "<=",
                                    _num(th, "margin_a"), "A"),
    "winding_limit": lambda f, th: _line("peak winding", _num(f, "peak_winding_temp_k"), "<=",
                                         _num(th, "winding_max_k"), "K"),
    "sensor_timeout_reaction": lambda f, th: _line(
        "worst reaction", _num(f, "worst_reaction_s"), "<=", _num(th, "reaction_max_s"),
        "ms", 1e3),
    "fault_reaction": lambda f, th: _line(
        "worst reaction", _num(f, "worst_reaction_s"), "<=", _num(th, "reaction_max_s"),
        "ms", 1e3),
    "fault_tolerance": lambda f, th: _line(
        "injections not tolerated", _num(f, "failed_injections"), "<=", 0.0),
    "fault_latch": lambda f, th: _line(
        "latched faults released early", _num(f, "failed_injections"), "<=", 0.0),
    "run_on": lambda f, th: _line("worst run-on", _num(f, "worst_run_on_m"), "<=",
                                  _num(f, "limit_m"), "m"),
    "brake_cutoff": lambda f, th: _line("slowest brake cut-off", _num(f, "worst_reaction_s"),
                                        "<=", _num(th, "response_s"), "ms", 1e3),
    "walk_assist": lambda f, th: _line("fastest speed under walk assist",
                                       _num(f, "peak_driven_kmh"), "<=",
                                       _num(f, "limit_kmh"), "km/h"),
    "pedal_only_assist": lambda f, th: _line(
        "longest assist without pedalling", _num(f, "longest_unlawful_s"), "<=",
        _num(th, "grace_s"), "ms", 1e3),
    "activation": lambda f, th: _line("assist while switched off",
                                      _num(f, "assist_while_disabled_s"), "<=", 0.0, "s"),
    "cutoff_tolerance": lambda f, th: _line("no-load reached at", _num(f, "worst_noload_kmh"),
                                            "<=", _num(th, "tolerance_kmh"), "km/h"),
    "assist_ratio": lambda f, th: _line("worst excess over the ceiling",
                                        _num(f, "worst_excess"), "<=", _num(th, "margin")),
    "e2e_integrity": _e2e,
    "command_timing": _timing,
    "energy_audit": lambda f, th: _line("closure error", _num(f, "closure_error_pct"), "<=",
                                        _num(th, "closure_max_pct"), "%"),
    "bench_health": _bench,
}


def requirement(name: str) -> str:
    """The gate's requirement in words ('' for a gate this module does not know)."""
    return REQUIREMENTS.get(name, "")


def key_line(name: str, gate: Mapping[str, Any]) -> KeyLine | None:
    """The key figure of one gate's summary entry, or None (no such figure: not exercised)."""
    fn = _KEYS.get(name)
    if fn is None:
        return None
    return fn(gate.get("figures") or {}, gate.get("thresholds") or {})
