"""The verification items of plant.md, with plant.md's tolerances."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plant import verify
from plant.audit import IN_TERMS, OUT_TERMS, STORED_TERMS, audit_table
from plant.runner import OfflineResult

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

V0_TERMINAL_KMH = 50.73
V0_AT_20S_KMH = 32.3
COAST_TERMINAL_KMH = 32.4


@pytest.fixture(scope="module")
def cycle() -> OfflineResult:
    return verify.cycle_run()


@pytest.fixture(scope="module")
def coast() -> dict[str, float]:
    return verify.run_coast()


def test_v0_settles_onto_the_analytic_terminal_and_not_by_20s() -> None:
    fig = verify.run_v0()
    assert fig["v0_analytic_kmh"] == pytest.approx(V0_TERMINAL_KMH, abs=0.005)
    assert fig["v0_terminal_kmh"] == pytest.approx(V0_TERMINAL_KMH, rel=0.01)
    # "the curve flattened" is not convergence: at 20 s it is still ~18 km/h short
    assert fig["v0_at_20s_kmh"] == pytest.approx(V0_AT_20S_KMH, abs=0.1)
    assert fig["v0_terminal_kmh"] - fig["v0_at_20s_kmh"] > 15.0


def test_passive_coast_terminal(coast: dict[str, float]) -> None:
    assert coast["coast_analytic_kmh"] == pytest.approx(COAST_TERMINAL_KMH, abs=0.05)
    assert coast["coast_terminal_kmh"] == pytest.approx(COAST_TERMINAL_KMH, rel=0.01)
    # the full plant coasts slightly slower than the point mass: bearing and motor drag
    assert coast["coast_terminal_kmh"] < coast["coast_analytic_kmh"]


def test_coast_terminal_is_the_root_of_the_full_force_balance(coast: dict[str, float]) -> None:
    # the simulated terminal (400 s, ~30 approach time constants) sits on the balance root
    assert coast["coast_terminal_kmh"] == pytest.approx(coast["coast_balance_kmh"], rel=1e-6)
    # and at that speed the named drags add up to the push of gravity minus nothing else
    p = verify.default_params(verify.Route.constant(-0.03))
    vp = p.vehicle
    push_n = -vp.mass_kg * vp.gravity_mps2 * math.sin(math.atan(-0.03))
    drags = {k: v for k, v in coast.items() if k.startswith("coast_drag_")}
    assert set(drags) == {f"coast_drag_{k}_n" for k in ("aero", "rolling", "bearing", "motor")}
    assert all(v > 0.0 for v in drags.values())
    assert sum(drags.values()) == pytest.approx(push_n, rel=1e-9)


def test_the_gap_to_the_point_mass_is_the_bearing_and_motor_drag() -> None:
    # the same balance with bearings and motor removed is the point-mass formula, so the
    # 0.9 % between the two coast figures is those two drags and nothing unexplained
    p = verify.default_params(verify.Route.constant(-0.03))
    bare = verify.replace(
        p, vehicle=verify.replace(p.vehicle, bearing_torque_nm=0.0,
                                  bearing_viscous_nm_s_per_rad=0.0),
        drivetrain=verify.replace(p.drivetrain, motor_coupled=0.0))
    drag = verify.coast_drag_n(bare, 9.0)
    assert drag["bearing"] == 0.0 and drag["motor"] == 0.0
    assert verify.coast_balance_terminal_mps(bare, -0.03) == pytest.approx(
        verify.coast_analytic_terminal_mps(bare, -0.03), rel=1e-6)
    full_mps = verify.coast_balance_terminal_mps(p, -0.03)
    assert full_mps < verify.coast_analytic_terminal_mps(p, -0.03) * (1.0 - 0.005)


def test_coast_balance_refuses_a_grade_with_no_terminal() -> None:
    p = verify.default_params(verify.Route.constant(0.0))
    with pytest.raises(ValueError, match="no coast terminal"):
        verify.coast_balance_terminal_mps(p, 0.0)


def test_a_stop_of_pedalling_decelerates_as_the_coast_force_balance_says() -> None:
    """Item 7 (issue 12): 20 km/h on the flat, the crank on its freewheel, no current."""
    fig = verify.run_stop()
    assert fig["stop_cadence_max_rpm"] == 0.0  # the crank stands
    assert fig["stop_decel_1s_mps2"] == pytest.approx(fig["stop_balance_decel_1s_mps2"],
                                                      rel=0.01)
    assert fig["stop_speed_end_kmh"] == pytest.approx(fig["stop_balance_speed_end_kmh"],
                                                      rel=0.01)
    # about 0.16 m/s^2: the bike is still rolling at 15 km/h after 10 s
    assert 0.1 < fig["stop_decel_1s_mps2"] < 0.25
    assert 12.0 < fig["stop_speed_end_kmh"] < 17.0


def test_thermal_rc_steady_state_and_time_constant() -> None:
    fig = verify.run_thermal_rc()
    assert fig["thermal_rc_steady_c"] == pytest.approx(27.000, abs=0.0005)
    assert fig["thermal_rc_tau_s"] == pytest.approx(40.0, abs=0.05)


def test_reference_cycle_crosses_on_the_descent_and_peaks_at_the_coast_terminal(
        cycle: OfflineResult, coast: dict[str, float]) -> None:
    fig = verify.cycle_figures(cycle)
    tr = cycle.trace
    i = int(np.flatnonzero(tr["cross_up"] > 0.5)[0])
    assert tr["position_m"][i] > 90.0, "25 km/h must be crossed on the -3 % descent"
    assert abs(fig["speed_at_cross_kmh"] - 25.0) < 1e-6
    assert tr["time_s"][i] - 0.010 <= fig["cross_25kmh_s"] <= tr["time_s"][i]
    assert fig["peak_after_cross_kmh"] == pytest.approx(COAST_TERMINAL_KMH, rel=0.02)
    assert fig["peak_after_cross_kmh"] == pytest.approx(coast["coast_terminal_kmh"], rel=0.02)
    # the law cut the assist: no current request while above 25 km/h after the crossing
    fast = tr["speed_kmh"][i + 1:] >= 25.0
    assert np.all(tr["iq_ref_a"][i + 1:][fast] == 0.0)


def test_energy_audit_closes_with_every_accumulator_named(cycle: OfflineResult) -> None:
    table = audit_table(verify.final_energy(cycle))
    assert table["closure_error_pct"] < 0.05
    # the physics put energy through every path the reference cycle exercises
    for term in ("human", "battery_terminal"):
        assert table[f"{term}_j"] > 1000.0, term
    for term in OUT_TERMS:
        if term != "brake":  # the reference cycle's rider never brakes (nor walks)
            assert table[f"{term}_j"] > 1.0, term
    assert table["brake_j"] == 0.0 and table["walking_j"] == 0.0
    assert table["potential_j"] < 0.0  # the route ends below its start
    assert table["grade_vs_potential_j"] == pytest.approx(0.0, abs=1.0)
    assert set(IN_TERMS + OUT_TERMS + STORED_TERMS) <= {k[:-2] for k in table if k.endswith("_j")}


def test_energy_audit_detects_a_missing_flow(cycle: OfflineResult) -> None:
    """The audit is not vacuous: dropping any accumulator above 0.05 % of the input breaks it."""
    energy = verify.final_energy(cycle)
    table = audit_table(energy)
    limit_j = 0.0005 * table["energy_in_j"]
    dropped = 0
    for term in OUT_TERMS + STORED_TERMS:
        if abs(energy[f"e_{term}_j"]) > 2 * limit_j:
            broken = dict(energy, **{f"e_{term}_j": 0.0})
            assert audit_table(broken)["closure_error_pct"] > 0.05, term
            dropped += 1
    assert dropped >= 6


@pytest.mark.slow
def test_soak_band_with_and_without_derating() -> None:
    # 10 ms ticks of 10 x 1 ms RK4 substeps keep this test short; ``python -m plant.verify``
    # runs the same soak at the bench's 1 ms tick (figures in plant/README.md).
    with_derate = verify.soak_run(True, tick_s=0.01)
    without = verify.soak_run(False, tick_s=0.01)
    fig = verify.soak_figures(with_derate, without)
    assert 600.0 <= fig["case_cross_340k_s"] <= 1500.0
    assert 25.0 <= fig["winding_case_offset_k"] <= 50.0
    assert fig["iq_median_after_a"] < fig["iq_median_before_a"]
    assert fig["iq_median_before_a"] == pytest.approx(28.571, abs=0.01)
    assert fig["winding_peak_c"] < 120.0
    assert fig["winding_end_no_derate_c"] > 120.0
    assert fig["winding_peak_no_derate_c"] - fig["winding_peak_c"] >= 15.0


def test_verify_cli_prints_one_json_object(capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    # the CLI wiring, without the two 1800 s soaks and with short stand-in runs
    monkeypatch.setattr(verify, "V0_DURATION_S", 20.0)
    monkeypatch.setattr(verify, "COAST_DURATION_S", 20.0)
    assert verify.main(["--no-soak"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("v0_terminal_kmh", "v0_at_20s_kmh", "coast_terminal_kmh", "thermal_rc_steady_c",
                "thermal_rc_tau_s", "energy_closure_pct", "soak", "reference_cycle",
                "energy_audit"):
        assert key in result, key
    assert set(result["soak"]) >= {"case_cross_340k_s", "winding_case_offset_k",
                                   "iq_median_before_a", "iq_median_after_a", "winding_peak_c",
                                   "winding_peak_no_derate_c"}
    assert set(result["reference_cycle"]) == {"cross_25kmh_s", "speed_at_cross_kmh",
                                              "peak_after_cross_kmh"}
    assert math.isfinite(result["energy_closure_pct"])
