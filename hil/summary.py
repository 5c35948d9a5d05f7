"""``summary.json``: the machine-readable verdict and figures of one run (gates.md schema).

The keys of gates.md are fixed (more may be added, none renamed):
``verdict``, ``scenario``, ``time_mode``, ``sim_duration_s``,
``wall_duration_s``, ``dut`` {``command``, ``firmware_version``}, ``gates``
{name: {``verdict``, ``required``, ``figures``, ``thresholds``, plus
``failure``}}, ``bench`` {``tick_hz``, ``lateness_us`` {p50, p99, max},
``overruns``, ``frames_rx``, ``frames_tx``, plus ``frames_dropped``},
``energy_audit`` {``closure_error_pct``, every ``<term>_j`` and the totals of
``plant.audit.audit_table``: numbers only, its ``terms`` grouping stays in the
gate's figures}, ``mcap``.
Added: ``schema_version``, ``time_scale``, ``stop_reason``,
``required_gates``. Values are plain JSON (no NaN: missing figures are null).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hil.gates.results import RunVerdict
from hil.jsonvalues import json_clean
from hil.records import RunEnd, RunInfo

SCHEMA_VERSION = 1
SUMMARY_KEYS = ("verdict", "scenario", "time_mode", "sim_duration_s", "wall_duration_s", "dut",
                "gates", "bench", "energy_audit", "mcap")
# the parts of a summary that re-evaluating the run's MCAP must reproduce exactly
REPRODUCIBLE_KEYS = ("verdict", "gates", "bench", "energy_audit", "sim_duration_s")


def build_summary(info: RunInfo, end: RunEnd, result: RunVerdict, *, dut_command: str,
                  firmware_version: int | None, mcap_path: str) -> dict[str, Any]:
    """The summary.json dict of a finished run (gates.md schema exactly, plus a few keys)."""
    gates = {name: r.to_json() for name, r in result.gates.items()}
    bench_fig = gates.get("bench_health", {}).get("figures", {})
    lateness = bench_fig.get("lateness_us") or {}
    audit_fig = dict(gates.get("energy_audit", {}).get("figures", {}))
    audit_fig.pop("violations", None)
    audit_fig.pop("excused_violations", None)
    audit_fig.pop("audit_time_s", None)
    energy = {"closure_error_pct": audit_fig.pop("closure_error_pct", None),
              **{k: v for k, v in audit_fig.items() if not isinstance(v, dict | list)}}
    summary: dict[str, Any] = {
        "verdict": str(result.verdict),
        "scenario": info.scenario,
        "time_mode": info.time_mode,
        "sim_duration_s": end.sim_time_s,
        "wall_duration_s": end.wall_duration_s,
        "dut": {"command": dut_command, "firmware_version": firmware_version},
        "gates": gates,
        "bench": {
            "tick_hz": info.tick_hz,
            "lateness_us": {"p50": lateness.get("p50"), "p99": lateness.get("p99"),
                            "max": lateness.get("max")},
            "overruns": max(end.overruns, int(bench_fig.get("overruns") or 0)),
            "frames_rx": end.frames_rx,
            "frames_tx": end.frames_tx,
            "frames_dropped": end.frames_dropped,
            "transport_drops": int(bench_fig.get("transport_drops") or 0),
            "peer_drops": int(bench_fig.get("peer_drops") or 0),
            "frames_invalid": int(bench_fig.get("rx_invalid") or 0),
            "frames_invalid_by_error": dict(bench_fig.get("rx_invalid_by_error") or {}),
        },
        "energy_audit": energy,
        "mcap": mcap_path,
        "schema_version": SCHEMA_VERSION,
        "time_scale": info.time_scale,
        "stop_reason": end.stop_reason,
        "required_gates": list(info.required_gates),
        # the market the legal verdicts hold for (legal.md; a run before profiles: EU)
        "profile": str((info.hmi or {}).get("profile", "EU")),
    }
    cleaned: dict[str, Any] = json_clean(summary)
    return cleaned


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    """Write ``summary`` as indented JSON (strict: no NaN can slip through)."""
    text = json.dumps(summary, indent=2, allow_nan=False, sort_keys=False)
    Path(path).write_text(text + "\n", encoding="utf-8")


def compare_summaries(stored: dict[str, Any], fresh: dict[str, Any]) -> list[str]:
    """Differences between two summaries in the parts a re-evaluation must reproduce.

    Returns one line per difference, naming the JSON path and both values;
    empty when they agree exactly (floats compared after the JSON round trip
    both went through, so identical numbers compare equal).
    """
    a = json.loads(json.dumps({k: stored.get(k) for k in REPRODUCIBLE_KEYS}))
    b = json.loads(json.dumps({k: fresh.get(k) for k in REPRODUCIBLE_KEYS}))
    out: list[str] = []
    _diff(a, b, "", out)
    return out


# Timing percentiles a re-evaluation reproduces only to the stated resolution: files written
# before the streaming percentiles (hil/gates/quantiles.py) hold numpy's interpolated values.
_RESOLVED_KEYS = ("lateness_us.p50", "lateness_us.p99", "drift_us.p50", "drift_us.p99",
                  "lateness_p99_us")


def event_differences(stored: dict[str, Any], fresh: dict[str, Any]) -> list[str]:
    """Differences between a gate event logged live and its re-evaluation (the timing
    percentiles in a detail compared to their resolution, as in :func:`compare_summaries`)."""
    out: list[str] = []
    _diff(stored, fresh, "", out)
    return out


def within_resolution(path: str, a: Any, b: Any) -> bool:
    """Whether ``a`` and ``b`` at ``path`` agree to the timing figures' resolution (1 us, or
    1 % above 10 ms), for the percentile figures named in ``_RESOLVED_KEYS``."""
    if not path.endswith(_RESOLVED_KEYS):
        return False
    if (isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, int | float)
            or not isinstance(b, int | float)):
        return False
    return abs(a - b) <= max(1.0, 0.01 * max(abs(a), abs(b)))


def _diff(a: Any, b: Any, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            p = f"{path}.{k}" if path else str(k)
            if k not in a:
                out.append(f"{p}: missing from the stored summary (recomputed {b[k]!r})")
            elif k not in b:
                out.append(f"{p}: stored {a[k]!r} but not recomputed")
            else:
                _diff(a[k], b[k], p, out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, f"{path}[{i}]", out)
    elif a != b and not within_resolution(path, a, b):
        out.append(f"{path}: stored {a!r}, recomputed {b!r}")
