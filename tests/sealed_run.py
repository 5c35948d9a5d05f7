"""One scenario through the ``hil run`` CLI over udp_multicast, then ``hil check`` on its MCAP.

For the sealed end-to-end tests (run them inside ``scripts/sealed``): the real bench and
the real controller process, the summary the run stored, and whether ``hil check``
re-judges the MCAP to that summary.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class SealedRun:
    """What one :func:`run_sealed` gave: the run's process, its summary.json, its MCAP and
    ``hil check``'s process on that MCAP (None when not asked for)."""

    proc: subprocess.CompletedProcess[str]
    summary: dict[str, Any]
    mcap: Path
    check: subprocess.CompletedProcess[str] | None


def run_sealed(scenario: str | Path, out: Path, *, channel: str, controller_fault: str = "",
               profile: str = "", time_mode: str = "lockstep", extra: Sequence[str] = (),
               timeout_s: float = 600, check: bool = True) -> SealedRun:
    """Run ``scenario`` (a name or a file) against ``hil-controller`` (with ``--fault
    controller_fault`` if given) on the multicast group ``channel``, into ``out``.

    ``extra`` goes to ``hil run`` as it is (e.g. a bench-side ``--fault``). Asserts the run
    wrote its summary.json and ``<scenario>.mcap``; then, with ``check``, runs ``hil check``
    on the MCAP (its output is the caller's to judge).
    """
    controller = "hil-controller" + (f" --fault {controller_fault}" if controller_fault else "")
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", str(scenario),
            *(["--profile", profile] if profile else []),
            "--controller", controller, "--interface", "udp_multicast", "--channel", channel,
            "--time-mode", time_mode, "--out", str(out), "--quiet", "--no-report", *extra]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL)
    summary_path = out / "summary.json"
    mcap = out / f"{Path(scenario).stem}.mcap"
    assert summary_path.exists() and mcap.exists(), proc.stdout + proc.stderr
    summary = json.loads(summary_path.read_text())
    checked = None
    if check:
        checked = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(mcap)],
                                 capture_output=True, text=True, timeout=300)
    return SealedRun(proc, summary, mcap, checked)


def reproduced(run: SealedRun) -> tuple[bool, str]:
    """Whether ``hil check`` said the stored summary was reproduced; and its output."""
    assert run.check is not None, "run_sealed(..., check=False) ran no hil check"
    return ("stored summary reproduced" in run.check.stdout,
            run.check.stdout + run.check.stderr)
