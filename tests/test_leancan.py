"""python-can without asammdf in the bench-run and controller processes (hil/leancan.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hil.leancan import skip_mf4


def _python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=120, env={**os.environ, **env})


def test_a_process_that_skips_mf4_imports_can_without_asammdf(tmp_path: Path) -> None:
    proc = _python(f"""
        import sys
        from hil.leancan import skip_mf4
        assert skip_mf4()
        import can
        assert sys.modules["asammdf"] is None, "asammdf was imported"
        bus = can.Bus(interface="virtual", channel="leancan")  # python-can itself works
        bus.shutdown()
        try:
            can.MF4Writer({str(tmp_path / "x.mf4")!r})
        except NotImplementedError as exc:
            print("refused:", exc)
    """)
    assert proc.returncode == 0, proc.stderr
    assert "refused: The asammdf package was not found" in proc.stdout


def test_too_late_once_can_is_imported() -> None:
    import can  # noqa: F401  (the test process has it, with asammdf)

    before = sys.modules.get("asammdf", "absent")
    assert skip_mf4() is False
    assert sys.modules.get("asammdf", "absent") is before


@pytest.mark.parametrize("entry", ["hil.controller.main", "hil.cli.main"])
def test_the_controller_and_a_bench_run_start_without_asammdf(entry: str) -> None:
    """Both entry points, run until python-can has opened (and refused) a bus."""
    argv = [] if entry == "hil.controller.main" else [
        "run", "--scenario", "reference_cycle", "--controller", "external", "--no-log",
        "--no-report", "--quiet", "--start-timeout", "1"]
    proc = _python(f"""
        import sys
        import {entry} as entry
        try:
            rc = entry.main({argv!r})
        except SystemExit as exc:
            rc = exc.code
        import can  # already imported by the run, if it got as far as its bus
        print("rc", rc, "asammdf", sys.modules.get("asammdf", "absent"))
    """, CAN_INTERFACE="socketcan", CAN_CHANNEL="vcan9")
    assert "rc 3" in proc.stdout, (proc.stdout, proc.stderr)  # the bus refused: a config error
    assert "asammdf None" in proc.stdout, proc.stdout
