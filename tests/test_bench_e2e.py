"""End to end: `hil run` against the reference controller in another process, over udp_multicast.

Everything here runs inside a private loopback-only network namespace (the
``sealed`` marker; `scripts/sealed` provides it), so no frame leaves the
machine. Each run is a real bench process starting a real controller process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

GROUP = "239.74.163.2"
CONTROLLER = f"{sys.executable} -m hil.controller.main"
CONTROLLER_GATES = ("cutoff_command", "cutoff_torque", "reengage_hysteresis", "current_cap",
                    "derating", "winding_limit", "sensor_timeout_reaction", "e2e_integrity",
                    "command_timing")


@dataclass
class Run:
    code: int
    out: Path
    stdout: str
    stderr: str

    @property
    def summary(self) -> dict[str, Any]:
        return json.loads((self.out / "summary.json").read_text())

    def verdicts(self) -> dict[str, str]:
        return {name: g["verdict"] for name, g in self.summary["gates"].items()}

    @property
    def mcap(self) -> Path:
        return Path(self.summary["mcap"])


def hil_run(out: Path, scenario: str, *, fault: str | None = None, extra: tuple[str, ...] = (),
            timeout_s: float = 900.0) -> Run:
    controller = CONTROLLER + (f" --fault {fault}" if fault else "")
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", scenario,
            "--controller", controller, "--interface", "udp_multicast", "--channel", GROUP,
            "--time-mode", "lockstep", "--out", str(out), "--quiet", *extra]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL)
    return Run(proc.returncode, out, proc.stdout, proc.stderr)


def controller_pids(log: Path | None = None) -> set[int]:
    """Running reference-controller processes (by command line); with ``log``, only those
    writing their output to it (the bench sends a controller's stdout to the run folder's
    ``controller.log``): the other xdist worker starts controllers of its own meanwhile."""
    pids = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
                stdout = os.readlink(entry / "fd" / "1") if log is not None else ""
            except OSError:
                continue
            if b"hil.controller.main" in cmdline and b"pytest" not in cmdline and (
                    log is None or stdout == str(log)):
                pids.add(int(entry.name))
    return pids


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return hil_run(tmp_path_factory.mktemp("ref"), "reference_cycle")


def test_reference_cycle_passes(reference_run: Run) -> None:
    run = reference_run
    assert run.code == 0, run.stdout + run.stderr
    s = run.summary
    assert s["verdict"] == "PASS"
    assert s["time_mode"] == "LOCKSTEP" and s["scenario"] == "reference_cycle"
    assert s["sim_duration_s"] == pytest.approx(60.0, abs=0.011)
    for gate in s["gates"].values():
        if gate["required"]:
            assert gate["verdict"] == "PASS", gate
    cut = s["gates"]["cutoff_command"]["figures"]
    assert abs(cut["crossing_speed_kmh"] - 25.0) < 1e-6
    assert s["energy_audit"]["closure_error_pct"] < 0.05
    assert s["dut"]["firmware_version"] is not None


def test_mcap_read_back_matches_counters(reference_run: Run) -> None:
    from hil.mcaplog.reader import read_run

    s = reference_run.summary
    log = read_run(reference_run.mcap)
    counts = log.frame_counts()
    assert counts["rx"] == s["bench"]["frames_rx"]
    assert counts["tx"] == s["bench"]["frames_tx"]
    assert {"scenario", "dbc", "bench", "controller", "host", "time_mode"} <= set(log.metadata)
    assert log.metadata["scenario"]["name"] == "reference_cycle"
    assert "ebike.dbc" in log.attachments and "reference_cycle.toml" in log.attachments
    assert len(log.periods) == pytest.approx(6000, abs=2)
    # ICD 1.1: the rider's HMI every 20 ms of the run, with its default state
    hmi = [f for f in log.frames if f.message == "BENCH_HMI" and f.sim_time_s >= 0.0]
    assert len(hmi) == pytest.approx(3000, abs=2)
    default_state = {"AssistLevel": 2.0, "SystemEnable": 1.0, "WalkAssist": 0.0,
                     "FaultAck": 0.0, "BrakeLever": 0.0, "Profile": 0.0}
    for f in hmi:
        assert {k: v for k, v in (f.signals or {}).items() if k in default_state} \
            == default_state, f


def test_hil_check_reproduces_summary(reference_run: Run) -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(reference_run.mcap),
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rechecked = json.loads(proc.stdout)
    live = reference_run.summary
    assert rechecked["verdict"] == live["verdict"]
    for name, gate in live["gates"].items():
        assert rechecked["gates"][name]["verdict"] == gate["verdict"], name
        assert rechecked["gates"][name]["figures"] == gate["figures"], name


def test_sensor_dropout_passes(tmp_path: Path) -> None:
    run = hil_run(tmp_path, "sensor_dropout")
    assert run.code == 0, run.stdout + run.stderr
    gate = run.summary["gates"]["sensor_timeout_reaction"]
    assert gate["verdict"] == "PASS"
    assert gate["required"]


# variant -> (scenario, gates that must FAIL, gates that must still PASS)
FAULTS: dict[str, tuple[str, set[str], set[str]]] = {
    "late-cutoff": ("reference_cycle", {"cutoff_command", "cutoff_torque"},
                    {"current_cap", "winding_limit", "e2e_integrity", "command_timing"}),
    "slow-decay": ("reference_cycle", {"cutoff_command", "cutoff_torque"},
                   {"current_cap", "winding_limit", "e2e_integrity", "command_timing"}),
    "no-hysteresis": ("cutoff_hysteresis", {"reengage_hysteresis"},
                      {"current_cap", "winding_limit", "e2e_integrity", "command_timing"}),
    "over-cap": ("reference_cycle", {"current_cap"},
                 {"cutoff_command", "cutoff_torque", "e2e_integrity", "command_timing"}),
    "bad-crc": ("reference_cycle", {"e2e_integrity"},
                {"cutoff_command", "cutoff_torque", "current_cap", "command_timing"}),
    "stuck-counter": ("reference_cycle", {"e2e_integrity"},
                      {"current_cap", "winding_limit", "command_timing"}),
    "silent-after=20": ("reference_cycle", {"command_timing"},
                        {"current_cap", "winding_limit", "e2e_integrity"}),
    "ignore-sensor-timeout": ("sensor_dropout", {"sensor_timeout_reaction"},
                              {"cutoff_command", "cutoff_torque", "current_cap",
                               "e2e_integrity", "command_timing"}),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_fault_variant_fails_its_gates(tmp_path: Path, fault: str) -> None:
    scenario, must_fail, must_pass = FAULTS[fault]
    run = hil_run(tmp_path, scenario, fault=fault)
    assert run.code == 1, run.stdout + run.stderr
    verdicts = run.verdicts()
    assert run.summary["verdict"] == "FAIL"
    for gate in must_fail:
        assert verdicts[gate] == "FAIL", (gate, verdicts)
    for gate in must_pass:
        assert verdicts[gate] == "PASS", (gate, verdicts)


EXIT_CODES = {"PASS": 0, "FAIL": 1, "INCONCLUSIVE": 2}
RUN_STATE_RUNNING = 1
TIME_MODE_SCALED = 1


def test_scaled_run_is_paced_at_n_times_real_time_with_the_controller_slaved(
        tmp_path: Path) -> None:
    """SCALED x2 (ICD "Time modes"): the bench paces itself, the controller answers its clocks.

    What is held here is what load cannot change: the pacing (never faster than 2x),
    the clock's TimeMode/TimeScale, the answers' order, every unanswered clock accounted
    for by a kernel drop at the bench's or the controller's socket (``hil.transport``: a
    starved process's UDP receive buffer overflows), and the gates that do not depend
    on how fast the controller answers
    (PASS, or INCONCLUSIVE where a bench fault overlaps). Gates with reaction deadlines
    in sim time (cutoff, sensor timeout, command timing) do depend on it: at 2x a
    controller starved for 50 ms of wall time is 100 ms late, and the bench rightly
    says so; on a shared machine that happens, so they are not held. The exit code
    must still follow the verdict.
    """
    from hil.mcaplog.reader import read_run

    scenario = str(Path(__file__).parent / "files" / "gates_descent.toml")
    run = hil_run(tmp_path, scenario, extra=("--time-mode", "scaled:2"))
    s = run.summary
    assert run.code == EXIT_CODES[s["verdict"]], run.stdout + run.stderr
    assert s["time_mode"] == "SCALED" and s["time_scale"] == 2
    for gate in ("current_cap", "winding_limit", "e2e_integrity", "energy_audit"):
        result = s["gates"][gate]
        assert result["verdict"] in ("PASS", "INCONCLUSIVE"), (gate, result)
        if result["verdict"] == "INCONCLUSIVE":
            assert "bench_fault" in result["failure"], (gate, result)

    frames = read_run(run.mcap).frames
    clocks = [f for f in frames if f.message == "BENCH_Clock" and f.direction == "tx"]
    assert {(f.signals["TimeMode"], f.signals["TimeScale"]) for f in clocks} == {
        (TIME_MODE_SCALED, 2)}
    running = [f for f in clocks if f.signals["RunState"] == RUN_STATE_RUNNING]
    assert len(running) == pytest.approx(800, abs=2)
    # paced on absolute deadlines: never faster than 2x (a late first clock shortens the
    # span by its lateness, hence the 5 % allowance); slower is possible under load
    sim_span_s = running[-1].sim_time_s - running[0].sim_time_s
    wall_span_s = (running[-1].wall_time_ns - running[0].wall_time_ns) / 1e9
    assert wall_span_s >= 0.95 * sim_span_s / 2, (wall_span_s, sim_span_s)
    # slaved: the commands answer clocks one each, in the clocks' order, echoing their
    # counters; a RUNNING clock left without its answer is one whose frame (or whose
    # answer) the kernel dropped from a full receive buffer, and the bench counted every
    # such drop. Matched greedily in frame order over all clocks (IDLE ones included:
    # those sent before the controller was up are simply never answered).
    commands = [f for f in frames if f.message == "MCU_Command"]
    answered = set()
    i = 0
    for cmd in commands:
        while i < len(clocks) and (clocks[i].signals["BENCH_Clock_Counter"]
                                   != cmd.signals["ClockCounterEcho"]):
            i += 1
        assert i < len(clocks), f"a command echoing no clock sent before it: {cmd}"
        answered.add(i)
        i += 1
    unanswered = sum(1 for k, f in enumerate(clocks)
                     if f.signals["RunState"] == RUN_STATE_RUNNING and k not in answered)
    drops = s["bench"]["transport_drops"] + s["bench"]["peer_drops"]
    assert unanswered <= drops, (unanswered, s["bench"])


def test_run_killed_with_sigkill_is_recoverable(tmp_path: Path) -> None:
    """SIGKILL the whole bench process group mid-run; recovery keeps all but the last second."""
    from hil.mcaplog.reader import read_run
    from hil.mcaplog.recover import recover_file

    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "soak_6pct",
            "--controller", CONTROLLER, "--interface", "udp_multicast", "--channel", GROUP,
            "--time-mode", "realtime", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    mcap = out / "soak_6pct.mcap"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not mcap.exists() or mcap.stat().st_size < 200_000):
        time.sleep(0.2)
    assert mcap.exists(), "the run never started logging"
    time.sleep(3.0)
    ours = controller_pids(out / "controller.log")
    assert len(ours) == 1, f"this run's controller not found: {ours}"
    killed_at_ns = time.monotonic_ns()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    # the controller (a process group of its own) must not outlive the bench
    deadline = time.monotonic() + 10
    while controller_pids(out / "controller.log") and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not controller_pids(out / "controller.log"), (
        f"the controller {ours} outlived the SIGKILLed bench")
    fixed = tmp_path / "fixed.mcap"
    stats = recover_file(mcap, fixed)
    assert stats.messages > 0
    log = read_run(fixed)
    assert log.periods, "no plant state recovered"
    # the realtime run's sim clock runs with the wall clock: the last recovered period is
    # at most about 1 s older than the kill
    last_wall_ns = max(f.wall_time_ns for f in log.frames)
    assert killed_at_ns - last_wall_ns <= 1.2e9, (killed_at_ns - last_wall_ns) / 1e9


def test_controller_that_never_answers_is_a_clear_error(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
            "--controller", f"{sys.executable} -c 'import time; time.sleep(60)'",
            "--interface", "udp_multicast", "--channel", GROUP, "--time-mode", "lockstep",
            "--out", str(tmp_path), "--quiet", "--start-timeout", "2"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 3
    assert "no MCU_Command" in proc.stderr


@pytest.fixture(scope="module")
def soak_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    """The 1800 s soak with the reference controller and with ``no-derate``, side by side.

    Two independent bench + controller pairs, run at the same time to use both cores.
    Each pair has a UDP port of its own: python-can binds every udp_multicast socket to
    the wildcard address, so a socket on one port hears every group joined on it unless
    ``IP_MULTICAST_ALL`` is off on it, as ``hil.bus.open_bus`` has it for the bench and
    the reference controller (a group each now separates them; the ports stay).
    """
    runs: dict[str, tuple[Path, subprocess.Popen[str]]] = {}
    for i, fault in enumerate((None, "no-derate")):
        out = tmp_path_factory.mktemp(f"soak{i}")
        controller = CONTROLLER + (f" --fault {fault}" if fault else "")
        argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "soak_6pct",
                "--controller", controller, "--interface", "udp_multicast",
                "--channel", GROUP, "--bus-config", f"port={43120 + i}",
                "--time-mode", "lockstep",
                "--out", str(out), "--quiet"]
        runs[fault or "reference"] = (out, subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            stdin=subprocess.DEVNULL))
    done: dict[str, Run] = {}
    for name, (out, proc) in runs.items():
        stdout, stderr = proc.communicate(timeout=3600)
        done[name] = Run(proc.returncode, out, stdout, stderr)
    return done


@pytest.mark.slow
@pytest.mark.release  # the 1800 s soak pair: scripts/test runs it last, in its budget
@pytest.mark.timeout(3600)
def test_soak_passes_with_derating_in_band(soak_runs: dict[str, Run]) -> None:
    run = soak_runs["reference"]
    assert run.code == 0, run.stdout + run.stderr
    d = run.summary["gates"]["derating"]
    assert d["verdict"] == "PASS"
    fig = d["figures"]
    assert 600.0 <= fig["engage_time_s"] <= 1500.0
    assert 25.0 <= fig["winding_case_offset_k"] <= 50.0
    assert fig["median_iq_after_a"] < fig["median_iq_before_a"]
    assert run.summary["gates"]["winding_limit"]["verdict"] == "PASS"
    assert run.summary["gates"]["winding_limit"]["figures"]["peak_winding_temp_c"] < 120.0


# hil check and hil report read a run one record at a time (hil/mcaplog/stream.py): on the
# 1800 s soak's 134 MB MCAP they must fit in an address space a record-per-object reader
# (2.7 GB peak before) could not; measured peaks are in the README (benchmarks/
# long_run_memory.py), the limit leaves room for Python, numpy and matplotlib's own mappings.
REPORT_ADDRESS_SPACE_BYTES = 1536 << 20


def _limited(argv: list[str]) -> subprocess.CompletedProcess[str]:
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS,
                           (REPORT_ADDRESS_SPACE_BYTES, REPORT_ADDRESS_SPACE_BYTES))

    return subprocess.run([sys.executable, "-m", "hil.cli.main", *argv], capture_output=True,
                          text=True, timeout=1800, stdin=subprocess.DEVNULL, preexec_fn=limit)


@pytest.mark.slow
@pytest.mark.release  # the 1800 s soak pair: scripts/test runs it last, in its budget
@pytest.mark.timeout(3600)
def test_the_soak_is_checked_and_reported_in_bounded_memory(soak_runs: dict[str, Run],
                                                            tmp_path: Path) -> None:
    from hil.summary_diff import differences

    run = soak_runs["reference"]
    mcap = run.out / "soak_6pct.mcap"
    assert mcap.stat().st_size > 100e6
    check = _limited(["check", str(mcap)])
    assert check.returncode == 0, check.stdout + check.stderr
    assert "stored summary reproduced" in check.stdout
    report = _limited(["report", str(mcap), "--out", str(tmp_path)])
    assert report.returncode == 0, report.stdout + report.stderr
    # the same summary.json as the bench's own, written live (verdicts and every figure)
    assert differences(run.summary, json.loads((tmp_path / "summary.json").read_text())) == []
    assert (tmp_path / "report.html").stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.release  # the 1800 s soak pair: scripts/test runs it last, in its budget
@pytest.mark.timeout(3600)
def test_soak_without_derating_fails(soak_runs: dict[str, Run]) -> None:
    run = soak_runs["no-derate"]
    assert run.code == 1, run.stdout + run.stderr
    v = run.verdicts()
    assert v["derating"] == "FAIL" and v["winding_limit"] == "FAIL"
    assert v["current_cap"] == "PASS" and v["e2e_integrity"] == "PASS"
    hot = run.summary["gates"]["winding_limit"]["figures"]["peak_winding_temp_c"]
    cool = soak_runs["reference"].summary["gates"]["winding_limit"]["figures"][
        "peak_winding_temp_c"]
    assert hot > 120.0 and hot - cool >= 15.0, (hot, cool)


THINNED = """
name = "{name}"
duration_s = 20.0
required_gates = ["cutoff_command", "current_cap", "e2e_integrity", "command_timing"]
[route]
position_m = [0.0, 25.0, 90.0]
grade = [0.0, 0.06, -0.03]
[rider]
target_speed_kmh = 27.0
"""


def test_a_thinned_state_log_keeps_every_frame_and_the_live_verdicts(tmp_path: Path) -> None:
    """``[log] state_hz = 10``: a tenth of the plant records, every frame, the same summary."""
    from hil.mcaplog.reader import read_run
    from hil.summary_diff import differences

    runs = {}
    for name, extra in (("full", ""), ("thin", "[log]\nstate_hz = 10\n")):
        scenario = tmp_path / f"{name}.toml"
        scenario.write_text(THINNED.format(name=name) + extra)
        runs[name] = hil_run(tmp_path / name, str(scenario))
        assert runs[name].code == 0, runs[name].stdout + runs[name].stderr
    full, thin = runs["full"].summary, runs["thin"].summary
    diffs = [d for d in differences(full, thin) if not d.startswith(("/scenario", "/mcap"))]
    assert diffs == []  # the gates saw every period live
    log_full, log_thin = read_run(runs["full"].mcap), read_run(runs["thin"].mcap)
    assert log_thin.info.state_every == 10 and log_full.info.state_every == 1
    assert len(log_thin.periods) == len(log_full.periods) // 10 == 200
    assert [p.sim_time_s for p in log_thin.periods] == [
        p.sim_time_s for p in log_full.periods[::10]]
    assert log_thin.frame_counts() == log_full.frame_counts()  # the frames always complete
    assert runs["thin"].mcap.stat().st_size < 0.8 * runs["full"].mcap.stat().st_size
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(runs["thin"].mcap)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # the live PASS
    assert "not re-evaluated" in proc.stdout and "every frame" in proc.stdout
    html = (tmp_path / "thin" / "report.html").read_text()
    assert "logged its plant state every 10th period" in html
    assert json.loads((tmp_path / "thin" / "summary.json").read_text())["verdict"] == "PASS"


@pytest.mark.slow
@pytest.mark.release  # the 1800 s soak pair: scripts/test runs it last, in its budget
@pytest.mark.timeout(3600)
def test_the_soak_cut_short_is_recovered_in_bounded_memory(soak_runs: dict[str, Run],
                                                          tmp_path: Path) -> None:
    """``hil recover`` of the soak's MCAP cut at 90 % (a SIGKILL late in a long run)."""
    mcap = soak_runs["reference"].out / "soak_6pct.mcap"
    cut = tmp_path / "cut.mcap"
    with mcap.open("rb") as src, cut.open("wb") as dst:
        left = int(mcap.stat().st_size * 0.9)
        while left > 0:
            block = src.read(min(left, 1 << 20))
            dst.write(block)
            left -= len(block)
    out = tmp_path / "recovered.mcap"
    proc = _limited(["recover", str(cut), "-o", str(out)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "run end: missing" in proc.stdout
    periods = int(proc.stdout.split(" plant periods")[0].rsplit(" ", 1)[1])
    assert 150_000 < periods < 180_000  # about 90 % of the 180 000 periods
