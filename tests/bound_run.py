"""One LOCKSTEP ``reference_cycle`` with the bench and the reference controller both bound."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any


def run_bound(binding: Path, out: Path, group: str, fault: str | None = None
              ) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    """Run it over udp_multicast on ``group`` (inside ``scripts/sealed``); (process, summary)."""
    controller = (f"{sys.executable} -m hil.controller.main --binding {binding}"
                  + (f" --fault {fault}" if fault else ""))
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
         "--binding", str(binding), "--controller", controller, "--interface",
         "udp_multicast", "--channel", group, "--time-mode", "lockstep", "--out", str(out),
         "--quiet", "--no-report"], capture_output=True, text=True, timeout=900,
        stdin=subprocess.DEVNULL)
    return proc, json.loads((out / "summary.json").read_text())
