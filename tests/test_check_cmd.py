"""``hil check``: re-evaluate a run's MCAP (written by the real RunLogWriter) and compare."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from gate_streams import ramp, simulate, write_run

from hil.cli.main import main
from hil.gates import GateSet
from hil.mcaplog.writer import RunLogWriter
from hil.records import FrameRecord

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

CLIMB = ramp([(0.0, 20.0), (4.0088, 28.0)])
EXERCISED = ("cutoff_command", "current_cap", "e2e_integrity", "command_timing", "bench_health")


@pytest.fixture(scope="module")
def pass_run():
    return simulate(duration_s=3.0, speed_kmh=CLIMB, required=EXERCISED)


def test_check_reproduces_a_passing_run(tmp_path, pass_run, capsys):
    path = tmp_path / "run.mcap"
    summary = write_run(path, pass_run)
    assert summary["verdict"] == "PASS"
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "stored summary reproduced: identical verdicts and figures" in out
    assert "gate events logged live" in out
    assert "cutoff_command           PASS" in out
    assert "energy_audit             NOT_EXERCISED  no" in out


def test_check_json_output(tmp_path, pass_run, capsys):
    path = tmp_path / "run.mcap"
    summary = write_run(path, pass_run)
    assert main(["check", "--json", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stored_summary_matches"] is True and out["differences"] == []
    assert out["gates"] == json.loads(json.dumps(summary["gates"]))
    assert out["verdict"] == "PASS" and out["dut"]["command"] == "hil-controller"


@pytest.mark.parametrize(("kw", "code"), [
    ({"faults": ("over-cap",)}, 1),
    ({"required": ("cutoff_torque", *EXERCISED)}, 2),  # required, but the run is too short
])
def test_check_exit_code_follows_the_verdict(tmp_path, kw, code, capsys):
    path = tmp_path / "run.mcap"
    run = simulate(duration_s=3.0, speed_kmh=CLIMB, **{"required": EXERCISED, **kw})
    write_run(path, run)
    assert main(["check", str(path)]) == code
    out = capsys.readouterr().out
    assert "identical verdicts and figures" in out


def test_check_reports_a_summary_that_does_not_match(tmp_path, pass_run, capsys):
    def tamper(s: dict) -> None:
        s["gates"]["cutoff_command"]["figures"]["latency_s"] = 0.001
        s["verdict"] = "FAIL"

    path = tmp_path / "run.mcap"
    write_run(path, pass_run, tamper=tamper)
    assert main(["check", str(path)]) == 3
    err = capsys.readouterr().err
    assert "differs from the stored summary or events in 2 place(s)" in err
    assert "gates.cutoff_command.figures.latency_s: stored 0.001, recomputed 0.0045" in err
    assert "verdict: stored 'FAIL', recomputed 'PASS'" in err


def test_check_reports_live_events_that_do_not_match(tmp_path, capsys):
    run = simulate(duration_s=3.0, speed_kmh=CLIMB, required=EXERCISED, faults=("over-cap",))
    gs = GateSet(run.info)
    fail_seq = next(e.seq for r in run.records for e in gs.on_record(r)
                    if e.gate == "current_cap" and str(e.verdict) == "FAIL")
    path = tmp_path / "run.mcap"
    write_run(path, run, drop_event=fail_seq)
    assert main(["check", str(path)]) == 3
    err = capsys.readouterr().err
    assert "gate event" in err and "'gate': 'current_cap', 'verdict': 'FAIL'" in err


def test_check_without_a_stored_summary(tmp_path, pass_run, capsys):
    path = tmp_path / "run.mcap"
    write_run(path, pass_run, with_summary=False)
    assert main(["check", str(path)]) == 0
    assert "no stored summary in the file" in capsys.readouterr().out


def test_check_refuses_a_truncated_or_missing_file(tmp_path, pass_run, capsys):
    path = tmp_path / "run.mcap"
    write_run(path, pass_run)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["check", str(cut)]) == 3
    assert "hil recover" in capsys.readouterr().err
    assert main(["check", str(tmp_path / "nope.mcap")]) == 3
    assert "error:" in capsys.readouterr().err


def test_check_refuses_a_run_without_its_end_record(tmp_path, pass_run, capsys):
    path = tmp_path / "run.mcap"
    w = RunLogWriter(path, metadata={}, attachments=[])
    w.start(pass_run.info)
    for rec in pass_run.records[:200]:
        (w.write_frame if isinstance(rec, FrameRecord) else w.write_period)(rec)
    w.finish_incomplete("test: the bench died")
    assert main(["check", str(path)]) == 3
    assert "no run-end record" in capsys.readouterr().err


# ------------------------------------------------------------- real runs (sealed namespace)
GROUP = "239.74.163.2"
SCENARIO = Path(__file__).parent / "files" / "gates_descent.toml"


def hil_run(out: Path, fault: str | None) -> subprocess.CompletedProcess[str]:
    controller = f"{sys.executable} -m hil.controller.main" + (f" --fault {fault}" if fault
                                                                else "")
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", str(SCENARIO),
            "--controller", controller, "--interface", "udp_multicast", "--channel", GROUP,
            "--time-mode", "lockstep", "--out", str(out), "--quiet"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module", params=[None, "late-cutoff"])
def real_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    proc = hil_run(out, request.param)
    return request.param, proc, out


@pytest.mark.sealed
def test_check_reproduces_a_real_run(real_run):
    fault, proc, out = real_run
    summary = json.loads((out / "summary.json").read_text())
    verdicts = {n: g["verdict"] for n, g in summary["gates"].items()}
    # the drop-out (0.5-1.0 s) puts the controller in FAULT across the crossing (~1.3 s)
    assert verdicts["sensor_timeout_reaction"] == "PASS", proc.stderr
    assert summary["gates"]["cutoff_command"]["figures"]["crossing_count"] == 1
    if fault is None:
        assert proc.returncode == 0 and summary["verdict"] == "PASS", proc.stdout + proc.stderr
        assert verdicts["cutoff_command"] == "PASS"
    else:
        # the late variant breaks the cutoff one of the two ways the gate names: no
        # cutoff within the deadline, or (when a sensor FAULT clears above 25 km/h)
        # assist asked for again; which one depends on where the rider puts the crossing
        assert proc.returncode == 1 and summary["verdict"] == "FAIL", proc.stdout + proc.stderr
        failure = summary["gates"]["cutoff_command"]["failure"]
        assert verdicts["cutoff_command"] == "FAIL"
        assert failure["problem"].startswith(("assist commanded above 25 km/h",
                                              "no CUTOFF command with IqRequest <= 0")), failure
        assert failure["sim_time_s"] >= summary["gates"]["cutoff_command"]["figures"][
            "crossing_time_s"]
        for name in ("current_cap", "e2e_integrity", "command_timing", "energy_audit",
                     "bench_health", "winding_limit"):
            assert verdicts[name] == "PASS", name
    mcap = Path(summary["mcap"])
    check = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(mcap)],
                           capture_output=True, text=True, timeout=300)
    assert check.returncode == proc.returncode, check.stdout + check.stderr
    assert "identical verdicts and figures, and the" in check.stdout
    as_json = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", "--json",
                              str(mcap)], capture_output=True, text=True, timeout=300)
    recomputed = json.loads(as_json.stdout)
    assert recomputed["stored_summary_matches"] is True
    assert recomputed["gates"] == summary["gates"]
    assert recomputed["bench"] == summary["bench"]
