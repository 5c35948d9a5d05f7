"""Run a campaign's runs on this machine, ``jobs`` at once, resumable.

Each run is the ``hil run`` CLI in its own process: sealed (a network namespace of its own,
even when the campaign runs sealed itself),
LOCKSTEP, its scenario file (the campaign's overrides applied, :mod:`hil.campaign.spec`)
written into its folder ``DIR/runs/<run id>/`` first, so the folder says exactly what ran.
A run whose folder already holds a finished ``summary.json`` is not run again (a campaign
interrupted and started again picks up where it stopped; a run a killed campaign left
running is stopped first, :func:`stop_orphan`). A run that crashed (an exit code
other than 0 PASS, 1 FAIL, 2 INCONCLUSIVE, or no summary) is retried once, then it is an
ERROR: never a verdict.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from hil import netns
from hil.campaign.spec import Campaign, Run, scenario_table

VERDICT_CODES = {0: "PASS", 1: "FAIL", 2: "INCONCLUSIVE"}
RUN_TIMEOUT_S = 3600.0
SCENARIO_FILE = "scenario.toml"
PID_FILE = "run.pid"  # the running hil run's process (a campaign killed mid-run leaves it)


@dataclass(frozen=True)
class Outcome:
    """How one run ended: its verdict (or ERROR), the folder, the wall time, why if ERROR."""

    run: Run
    verdict: str
    folder: Path
    wall_s: float
    attempts: int
    resumed: bool = False
    problem: str = ""


def run_folder(out: Path, run: Run) -> Path:
    return out / "runs" / run.run_id


def finished(folder: Path) -> dict[str, Any] | None:
    """The run's summary if it finished (a verdict in a readable summary.json, the run not
    cut short by a signal: a Ctrl-C'd campaign's runs stop "interrupted"), else None."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if summary.get("stop_reason") == "interrupted":
        return None
    return summary if summary.get("verdict") in VERDICT_CODES.values() else None


def run_in(folder: Path, scenario_toml: bytes, controller: str,
           binding: Path | None) -> int | None:
    """One ``hil run`` into ``folder`` (its scenario written there first, its output in
    run.log): the exit code, or None when it timed out."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SCENARIO_FILE).write_bytes(scenario_toml)
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario",
            str(folder / SCENARIO_FILE), "--controller", controller,
            "--time-mode", "lockstep", "--sealed", "--out", str(folder), "--quiet"]
    if binding is not None:
        argv += ["--binding", str(binding)]
    # a namespace of its own even when this process is sealed already (a test, a sealed
    # shell): runs side by side must not hear each other's multicast group
    argv = netns.sealed_argv(argv)
    with open(folder / "run.log", "w") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        (folder / PID_FILE).write_text(str(proc.pid))
        try:
            return proc.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None
        finally:
            (folder / PID_FILE).unlink(missing_ok=True)


def stop_orphan(folder: Path) -> None:
    """A campaign killed mid-run (SIGKILL) leaves its runs' processes running on: before the
    run is started again, the one its folder names is stopped (SIGTERM: it ends its log and
    its controller; SIGKILL after 30 s), if it is still that run."""
    try:
        pid = int((folder / PID_FILE).read_text())
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except (OSError, ValueError):
        return
    if str(folder / SCENARIO_FILE) not in cmdline:
        return  # the pid is another process's now
    os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + 30.0
    while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    if Path(f"/proc/{pid}").exists():
        os.kill(pid, signal.SIGKILL)


def crash(code: int | None, folder: Path) -> str:
    """Why a run gave no verdict."""
    if code is None:
        return f"hil run timed out after {RUN_TIMEOUT_S:g} s"
    return f"hil run exited {code} without a verdict (see {folder / 'run.log'})"


def scenario_bytes(c: Campaign, run: Run) -> bytes:
    return tomli_w.dumps(scenario_table(c, run)).encode()


def binding_path(c: Campaign) -> Path | None:
    return c.path.parent / c.binding if c.binding is not None else None


def run_one(c: Campaign, run: Run, out: Path) -> Outcome:
    """One run (skipped if already finished), retried once after a crash."""
    folder = run_folder(out, run)
    done = finished(folder)
    if done is not None:
        return Outcome(run, str(done["verdict"]), folder, 0.0, 0, resumed=True)
    stop_orphan(folder)
    toml = scenario_bytes(c, run)
    problem = ""
    start = time.monotonic()
    for attempt in (1, 2):
        code = run_in(folder, toml, run.controller, binding_path(c))
        summary = finished(folder)
        if code in VERDICT_CODES and summary is not None:
            return Outcome(run, str(summary["verdict"]), folder, time.monotonic() - start,
                           attempt)
        problem = crash(code, folder)
    return Outcome(run, "ERROR", folder, time.monotonic() - start, 2, problem=problem)


class Progress:
    """The campaign's progress on one line per finished run: done, running, failed, ETA."""

    def __init__(self, total: int, write: Callable[[str], None]) -> None:
        self.total, self.write = total, write
        self.done = self.running = self.failed = 0
        self._walls: list[float] = []
        self._lock = threading.Lock()
        self._start = time.monotonic()

    def started(self) -> None:
        with self._lock:
            self.running += 1

    def finished(self, o: Outcome, jobs: int) -> None:
        with self._lock:
            self.running -= 1
            self.done += 1
            self.failed += o.verdict != "PASS"
            if not o.resumed:
                self._walls.append(o.wall_s)
            left = self.total - self.done
            mean = sum(self._walls) / len(self._walls) if self._walls else 0.0
            eta = mean * left / max(1, jobs)
            how = "already finished" if o.resumed else f"{o.wall_s:.0f} s"
            self.write(f"[{self.done}/{self.total}] {o.verdict:<12} {o.run.run_id} ({how}); "
                       f"running {self.running}, not PASS {self.failed}, ETA {eta:.0f} s")


def run_all(c: Campaign, out: Path, *, jobs: int,
            write: Callable[[str], None] = print) -> list[Outcome]:
    """Every run of ``c`` into ``out``, ``jobs`` at once; outcomes in the campaign's order."""
    runs = c.runs()
    progress = Progress(len(runs), write)

    def one(run: Run) -> Outcome:
        progress.started()
        outcome = run_one(c, run, out)
        progress.finished(outcome, jobs)
        return outcome

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return list(pool.map(one, runs))
