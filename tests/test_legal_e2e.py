"""The legal scenarios end to end: sealed LOCKSTEP, the real bench and controller process,
each legal variant failing the gate of its rule while the other legal gates pass, and
``hil check`` reproducing each run from its MCAP."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

LEGAL = ("run_on", "pedal_only_assist", "activation", "cutoff_tolerance", "assist_ratio")
CASES = [
    # scenario (and profile), variant, the gates that FAIL (every other gate judged PASSes)
    ("en15194_run_on", "", ()),
    ("en15194_run_on", "long-run-on", ("run_on",)),
    ("en15194_run_on", "assist-without-pedalling", ("pedal_only_assist",)),
    ("en15194_activation", "", ()),
    ("en15194_activation", "ignores-system-enable", ("activation",)),
    ("en15194_cutoff_ramp", "", ()),
    ("en15194_cutoff_ramp", "late-cutoff=28",  # a late cutoff breaks every cutoff gate
     ("cutoff_tolerance", "cutoff_command", "cutoff_torque", "reengage_hysteresis")),
    ("us_class_cutoff", "", ()),
    ("us_class_cutoff:US3", "", ()),
    ("jis_assist_ratio", "", ()),
    ("jis_assist_ratio", "eu-ratio-in-jp", ("assist_ratio",)),
]


@pytest.mark.sealed
@pytest.mark.heavy
@pytest.mark.parametrize(("scenario", "variant", "failing"), CASES)
def test_legal_scenario(tmp_path: Path, scenario: str, variant: str,
                        failing: tuple[str, ...]) -> None:
    controller = "hil-controller" + (f" --fault {variant}" if variant else "")
    scenario, _, market = scenario.partition(":")
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", scenario,
            *(["--profile", market] if market else []),
            "--controller", controller, "--interface", "udp_multicast", "--channel",
            "239.74.163.13", "--time-mode", "lockstep", "--out", str(tmp_path / "o"),
            "--quiet", "--no-report"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)
    summary_path = tmp_path / "o" / "summary.json"
    assert summary_path.exists(), proc.stdout + proc.stderr
    summary = json.loads(summary_path.read_text())
    verdicts = {g: v["verdict"] for g, v in summary["gates"].items()}
    assert {g for g, v in verdicts.items() if v == "FAIL"} == set(failing), verdicts
    assert all(v in ("PASS", "NOT_EXERCISED") for g, v in verdicts.items()
               if g not in failing), verdicts
    required = {g for g, v in summary["gates"].items() if v["required"]}
    assert set(LEGAL) & required  # the scenario requires its rule's gate
    for gate in required - set(failing):
        assert summary["gates"][gate]["verdict"] == "PASS", (gate, summary["gates"][gate])
    assert summary["verdict"] == ("FAIL" if failing else "PASS")
    if scenario == "en15194_run_on":
        stops = summary["gates"]["run_on"]["figures"]["stops"]
        assert [round(s["speed_kmh"]) for s in stops] == [15, 20, 24]
        worst = summary["gates"]["run_on"]["figures"]["worst_run_on_m"]
        assert (worst > 2.0) if variant == "long-run-on" else (worst < 0.5)
    if scenario != "en15194_cutoff_ramp" and "cutoff" in scenario or variant.startswith("late"):
        tolerance = summary["gates"]["cutoff_tolerance"]
        reached = tolerance["figures"]["worst_noload_kmh"]
        limit = tolerance["thresholds"]["tolerance_kmh"]
        assert (reached > limit) if failing else (reached <= limit)
        assert summary["profile"] == (market or ("US1" if "us_" in scenario else "EU"))
    if scenario == "jis_assist_ratio":
        ratio = summary["gates"]["assist_ratio"]["figures"]
        assert ratio["windows"] > 50, ratio
        assert (ratio["worst_excess"] > 0.05) if failing else (ratio["worst_excess"] <= 0.05)
        assert summary["profile"] == "JP"
    check = subprocess.run([sys.executable, "-m", "hil.cli.main", "check",
                            str(tmp_path / "o" / f"{scenario}.mcap")],
                           capture_output=True, text=True, timeout=300)
    assert "stored summary reproduced" in check.stdout, check.stdout + check.stderr
