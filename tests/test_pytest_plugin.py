"""The bench's pytest plugin (hil.pytest_plugin) as a controller team uses it: the example
repository's acceptance tests pass against the reference controller and fail, printing
the failing gate's figures and the report's path, against a fault variant."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _pytest(tmp_path: Path, name: str, *extra: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "pytest", "examples/controller_repo", "-q",
            "-p", "no:cacheprovider", "--hil-out", str(tmp_path / name),
            "--junitxml", str(tmp_path / f"{name}.xml"), *extra]
    return subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=1200,
                          stdin=subprocess.DEVNULL)


@pytest.mark.sealed
@pytest.mark.heavy
def test_the_example_controller_repo_against_the_reference_and_a_variant(
        tmp_path: Path) -> None:
    ok = _pytest(tmp_path, "reference")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "2 passed" in ok.stdout
    props = {p.get("name"): p.get("value")
             for p in ET.parse(tmp_path / "reference.xml").getroot().iter("property")}
    assert props["hil.quick_activation.verdict"] == "PASS"
    assert props["hil.quick_activation.activation"].startswith("PASS: assist while switched")
    assert Path(props["hil.quick_activation.report"]).exists()
    bad = _pytest(tmp_path, "variant", "--hil-controller",
                  "hil-controller --fault ignores-system-enable")
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "2 failed" in bad.stdout
    assert "gate activation: FAIL at" in bad.stdout
    assert "assist while switched off" in bad.stdout and "report: " in bad.stdout
