"""``hil dbc``: the summary and bus-load table, in process and as the installed command."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database

from hil.busload import bus_load
from hil.cli.main import EXIT_OK, EXIT_USAGE, main
from hil.codec import default_dbc_path

FILES = Path(__file__).resolve().parent / "files"


def _expected_total_percent() -> str:
    db = cantools.database.load_file(default_dbc_path(), strict=True)
    assert isinstance(db, Database)
    return f"{100 * bus_load(db).total_load_worst:.2f}"


def test_hil_dbc_prints_messages_signals_and_load(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dbc"]) == EXIT_OK
    out = capsys.readouterr().out
    icd = json.loads((FILES / "icd.json").read_text())
    for m in icd["messages"]:
        assert f"0x{m['id']:03X}  {m['name']}" in out
        for s in m["signals"]:
            assert s["name"] in out
    assert "Bus load at 500 kbit/s" in out
    total_line = next(line for line in out.splitlines() if " total " in line)
    assert total_line.split()[-1] == _expected_total_percent()
    assert "0 INIT, 1 ENABLED, 2 CUTOFF, 3 DERATE, 4 FAULT" in out


def test_hil_dbc_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dbc", str(default_dbc_path()), "--json", "--bitrate", "250000"]) == EXIT_OK
    data = json.loads(capsys.readouterr().out)
    assert data["bitrate_bps"] == 250_000
    assert len(data["messages"]) == 8
    assert f"{100 * data['total_load_worst'] / 2:.2f}" == _expected_total_percent()


def test_hil_dbc_broken_file_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dbc", str(FILES / "broken_overlap.dbc")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "overlapping" in err


def test_hil_dbc_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["dbc", str(tmp_path / "nope.dbc")]) == EXIT_USAGE
    assert "DBC file not found" in capsys.readouterr().err


def test_installed_hil_dbc_command() -> None:
    exe = shutil.which("hil", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("the hil entry point is not installed (pip install -e .)")
    out = subprocess.run([exe, "dbc", str(default_dbc_path()), "--no-signals"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    assert "BENCH_Clock" in out and "start|len" not in out
    assert out.splitlines()[-2].split()[-1] == _expected_total_percent()


def test_a_reader_that_stops_early_gets_no_traceback() -> None:
    """``hil dbc | head``: the pipe closes under the table; exit 141 (SIGPIPE's), no traceback."""
    exe = shutil.which("hil")
    argv = [exe] if exe else [sys.executable, "-m", "hil.cli.main"]
    proc = subprocess.Popen([*argv, "dbc"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the first line: the write hits a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err, err
