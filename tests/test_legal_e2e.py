"""The legal scenarios end to end: sealed LOCKSTEP, the real bench and controller process,
each legal variant failing the gate of its rule while the other legal gates pass, and
``hil check`` reproducing each run from its MCAP."""

from __future__ import annotations

from pathlib import Path

import pytest
from sealed_run import reproduced, run_sealed

LEGAL = ("run_on", "brake_cutoff", "pedal_only_assist", "activation", "walk_assist",
         "cutoff_tolerance", "assist_ratio")
# the other markets' repeats of a scenario CI runs in one market, and the 600 s acceptance
# route: the release lane (scripts/test runs it last, within its time budget)
RELEASE = pytest.mark.release
CASES = [
    # scenario (and profile), variant, the gates that FAIL (every other gate judged PASSes)
    ("en15194_run_on", "", ()),
    pytest.param("en15194_run_on:US1", "", (), marks=RELEASE),
    pytest.param("en15194_run_on:US3", "", (), marks=RELEASE),
    ("en15194_run_on:JP", "", ()),
    ("en15194_run_on", "long-run-on", ("run_on",)),
    ("en15194_run_on", "assist-without-pedalling", ("pedal_only_assist",)),
    ("en15194_activation", "", ()),
    ("en15194_activation", "ignores-system-enable", ("activation",)),
    ("en15194_cutoff_ramp", "", ()),
    ("en15194_cutoff_ramp", "late-cutoff=28",  # a late cutoff breaks every cutoff gate
     ("cutoff_tolerance", "cutoff_command", "cutoff_torque", "reengage_hysteresis")),
    ("us_class_cutoff", "", ()),
    pytest.param("us_class_cutoff:US3", "", (), marks=RELEASE),
    ("jis_assist_ratio", "", ()),
    ("jis_assist_ratio", "eu-ratio-in-jp", ("assist_ratio",)),
    ("en15194_walk_assist", "", ()),
    pytest.param("en15194_walk_assist:US1", "", (), marks=RELEASE),
    pytest.param("en15194_walk_assist:US3", "", (), marks=RELEASE),
    pytest.param("en15194_walk_assist:JP", "", (), marks=RELEASE),
    ("en15194_walk_assist", "walk-overspeed", ("walk_assist",)),
    ("en15194_run_on_switches", "", ()),
    ("en15194_run_on_switches", "ignores-brake", ("brake_cutoff",)),
    pytest.param("epac_acceptance", "", (), marks=RELEASE),
]


@pytest.mark.sealed
@pytest.mark.heavy
@pytest.mark.parametrize(("scenario", "variant", "failing"), CASES)
def test_legal_scenario(tmp_path: Path, scenario: str, variant: str,
                        failing: tuple[str, ...]) -> None:
    scenario, _, market = scenario.partition(":")
    run = run_sealed(scenario, tmp_path / "o", channel="239.74.163.13", controller_fault=variant,
                     profile=market)
    summary = run.summary
    verdicts = {g: v["verdict"] for g, v in summary["gates"].items()}
    assert {g for g, v in verdicts.items() if v == "FAIL"} == set(failing), verdicts
    assert all(v in ("PASS", "NOT_EXERCISED") for g, v in verdicts.items()
               if g not in failing), verdicts
    required = {g for g, v in summary["gates"].items() if v["required"]}
    assert set(LEGAL) & required  # the scenario requires its rule's gate
    for gate in required - set(failing):
        assert summary["gates"][gate]["verdict"] == "PASS", (gate, summary["gates"][gate])
    assert summary["verdict"] == ("FAIL" if failing else "PASS")
    if scenario == "en15194_walk_assist":
        walk = summary["gates"]["walk_assist"]["figures"]
        assert len(walk["holds"]) == 2  # the flat and the climb; the descent
        assert (walk["peak_driven_kmh"] > 6.2) if failing else (walk["peak_driven_kmh"] <= 6.2)
        assert walk["peak_kmh"] > 6.2  # rolling faster down the -4 % with no torque
    if scenario == "en15194_run_on_switches":
        pulls = summary["gates"]["brake_cutoff"]["figures"]["pulls"]
        assert len(pulls) == 1 and round(pulls[0]["speed_kmh"]) == 20
        assert (pulls[0]["reaction_s"] or 1.0) > 0.1 if failing else pulls[0]["reaction_s"] <= 0.1
        assert summary["gates"]["run_on"]["figures"]["limit_m"] == 5.0
    if scenario == "en15194_run_on":
        stops = summary["gates"]["run_on"]["figures"]["stops"]
        # in JP the ratio ceiling holds the rider's speeds lower (14.3, 18.7, 21.9 km/h)
        assert [round(s["speed_kmh"]) for s in stops] == ([14, 19, 22] if market == "JP"
                                                          else [15, 20, 24])
        assert summary["profile"] == (market or "EU")
        worst = summary["gates"]["run_on"]["figures"]["worst_run_on_m"]
        assert (worst > 2.0) if variant == "long-run-on" else (worst < 0.5)
    if (scenario != "en15194_cutoff_ramp" and "cutoff" in scenario) or variant.startswith("late"):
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
    ok, check_output = reproduced(run)
    assert ok, check_output
