"""``hil report`` as a real process: files written, exit code = verdict, clear usage errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_report_html import check_report_dir, write_synthetic_mcap

from hil.report import REPORT_FILES

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil.cli.main", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("cmd")
    return {"pass": write_synthetic_mcap(d / "pass.mcap"),
            "fail": write_synthetic_mcap(d / "fail.mcap", over_cap=True,
                                         command="hil-controller --fault over-cap")}


def test_report_verb_writes_files_and_exits_with_the_verdict(runs: dict[str, Path],
                                                             tmp_path: Path) -> None:
    res = _hil("report", str(runs["fail"]), "--out", str(tmp_path / "r"),
               "--baseline", str(runs["pass"]))
    assert res.returncode == 1, res.stderr
    assert "verdict: FAIL" in res.stdout
    assert "current_cap: PASS -> FAIL  REGRESSION" in res.stdout
    summary = check_report_dir(tmp_path / "r")
    assert summary["baseline"]["verdict"] == "PASS"


def test_default_out_is_the_mcap_folder(runs: dict[str, Path], tmp_path: Path) -> None:
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(runs["pass"].read_bytes())
    res = _hil("report", str(mcap))
    assert res.returncode == 0, res.stderr
    assert "verdict: PASS" in res.stdout
    assert all((tmp_path / n).is_file() for n in REPORT_FILES)


def test_missing_and_broken_files_exit_3_with_an_error_line(tmp_path: Path) -> None:
    res = _hil("report", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o"))
    assert res.returncode == 3
    assert res.stderr.startswith("error: ") and "no such MCAP" in res.stderr
    assert "Traceback" not in res.stderr
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 20)
    res = _hil("report", str(bad), "--out", str(tmp_path / "o"))
    assert res.returncode == 3 and "truncated" in res.stderr and "hil recover" in res.stderr
    assert not (tmp_path / "o").exists(), "nothing may be written for a broken input"
