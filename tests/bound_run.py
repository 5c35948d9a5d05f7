"""One run (LOCKSTEP ``reference_cycle`` unless told) with the bench and the reference
controller both bound."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

CUSTOMER = Path(__file__).resolve().parent.parent / "examples" / "customer_dbc"


def run_bound(binding: Path, out: Path, group: str, fault: str | None = None,
              time_mode: str = "lockstep", scenario: str = "reference_cycle"
              ) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    """Run it over udp_multicast on ``group`` (inside ``scripts/sealed``); (process, summary)."""
    controller = (f"{sys.executable} -m hil.controller.main --binding {binding}"
                  + (f" --fault {fault}" if fault else ""))
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "run", "--scenario", scenario,
         "--binding", str(binding), "--controller", controller, "--interface",
         "udp_multicast", "--channel", group, "--time-mode", time_mode, "--out", str(out),
         "--quiet", "--no-report"], capture_output=True, text=True, timeout=900,
        stdin=subprocess.DEVNULL)
    return proc, json.loads((out / "summary.json").read_text())


def clockless_customer(folder: Path) -> Path:
    """examples/customer_dbc without its clock frame (HIL_Sync): a REALTIME-only controller.

    Writes ``drive.dbc`` and ``drive.binding.toml`` into ``folder``; returns the binding.
    """
    dbc = re.sub(r"BO_ 1008 HIL_Sync:.*?\n\n", "", (CUSTOMER / "drive.dbc").read_text(),
                 flags=re.S)
    dbc = "\n".join(line for line in dbc.splitlines() if " 1008 " not in line) + "\n"
    (folder / "drive.dbc").write_text(dbc)
    text = (CUSTOMER / "drive.binding.toml").read_text()
    text = re.sub(r"\[clock\].*?(?=\n# drive.dbc says)", "", text, flags=re.S)
    text = text[:text.index("[e2e.HIL_Sync]")].replace(
        'clock_echo = "DU_TorqueCmd.SyncEcho"\n', "")
    assert "HIL_Sync" not in text and "HIL_Sync" not in dbc.split("CM_")[0]
    binding = folder / "drive.binding.toml"
    binding.write_text(text)
    return binding


def cut_reference_cycle(folder: Path, duration_s: float) -> Path:
    """``reference_cycle`` cut to ``duration_s`` (its cutoff crossing is at 19.9 s)."""
    text = (CUSTOMER.parent.parent / "scenarios" / "reference_cycle.toml").read_text()
    assert "duration_s = 60.0" in text
    path = folder / "reference_cycle_cut.toml"
    path.write_text(text.replace("duration_s = 60.0", f"duration_s = {duration_s}"))
    return path
