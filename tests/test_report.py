"""hil.report on the MCAP files of real runs: ``hil run`` of the reference controller (PASS)
and of its over-cap fault variant (FAIL), each produced once for this module.

Checked: the gate table of report.html lists every gate with the verdict and figures of
summary.json; junit.xml parses with junitparser with the right failure and skip counts;
regenerating from the MCAP alone gives the same summary.json (apart from the generation
time); the baseline view flags the regression; and a real headless Chromium, with no
network at all, opens report.html from disk with no request, no failure and no console
error, renders every plot, prints it, and saves screenshots (kept under
``$HIL_REPORT_ARTIFACTS`` when set, for people to look at).
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from junitparser import Failure, JUnitXml, Skipped
from test_report_browser import Chromium, needs_chromium
from test_report_html import check_report_dir, fetchable_refs

from hil.report import GENERATED_KEY, write_reports
from hil.report.values import format_value

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

RUN_TIMEOUT_S = 600
CONTROLLERS = {"pass": "hil-controller", "fail": "hil-controller --fault over-cap"}


def _hil(*args: str, timeout: float = RUN_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    # the controller is started by name: the venv's bin must be on PATH
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    return subprocess.run([sys.executable, "-m", "hil.cli.main", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL, env=env)


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    """Run folders of two real LOCKSTEP runs of reference_cycle (sealed udp_multicast)."""
    if importlib.util.find_spec("plant.realtime") is None:
        pytest.skip("hil run needs plant.realtime (the plant's tick stepper), not in this tree")
    base = tmp_path_factory.mktemp("real_runs")
    out: dict[str, Path] = {}
    for kind, controller in CONTROLLERS.items():
        d = base / kind
        res = _hil("run", "--sealed", "--scenario", "reference_cycle", "--controller",
                   controller, "--time-mode", "lockstep", "--quiet", "--out", str(d))
        assert res.returncode in (0, 1, 2), (
            f"hil run ({controller}) failed with exit {res.returncode}:\n"
            f"{res.stdout[-3000:]}\n{res.stderr[-5000:]}")
        out[kind] = d
    yield out


def _mcap(run_dir: Path) -> Path:
    return run_dir / "reference_cycle.mcap"


def _without_generated(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k != GENERATED_KEY}


def test_reports_of_real_runs_match_their_summary(real_runs: dict[str, Path]) -> None:
    summaries = {kind: check_report_dir(d) for kind, d in real_runs.items()}
    assert summaries["pass"]["verdict"] == "PASS", summaries["pass"]["gates"]
    assert summaries["fail"]["verdict"] == "FAIL"
    assert summaries["fail"]["gates"]["current_cap"]["verdict"] == "FAIL"
    assert summaries["pass"]["dut"]["command"] == "hil-controller"
    assert summaries["fail"]["dut"]["command"] == "hil-controller --fault over-cap"
    html = (real_runs["fail"] / "report.html").read_text()
    assert "hil-controller --fault over-cap" in html
    for needle in ("scenario file sha256", "DBC version", "bench version", "run date (UTC)",
                   "host", "LOCKSTEP"):
        assert needle in html, needle


def test_junit_of_real_runs_parses_with_the_right_counts(real_runs: dict[str, Path]) -> None:
    for d in real_runs.values():
        summary = json.loads((d / "summary.json").read_text())
        gates = summary["gates"]
        suites = list(JUnitXml.fromfile(str(d / "junit.xml")))
        assert len(suites) == 1
        suite = suites[0]
        assert suite.name == summary["scenario"]
        n_fail = sum(g["verdict"] == "FAIL" for g in gates.values())
        n_skip = sum(g["verdict"] in ("INCONCLUSIVE", "NOT_EXERCISED") for g in gates.values())
        assert (suite.tests, suite.failures, suite.skipped, suite.errors) == (
            len(gates), n_fail, n_skip, 0)
        props = {p.name: p.value for p in suite.properties()}
        assert float(props["sim_duration_s"]) == pytest.approx(summary["sim_duration_s"],
                                                               rel=1e-12)
        assert float(props["wall_duration_s"]) == pytest.approx(summary["wall_duration_s"],
                                                                rel=1e-12)
        for case in suite:
            name = case.name.removeprefix("gate.")
            assert case.classname == summary["scenario"]
            verdict = gates[name]["verdict"]
            kinds = [type(r) for r in case.result]
            if verdict == "FAIL":
                assert kinds == [Failure]
                moment = format_value(gates[name]["failure"]["sim_time_s"])
                assert f"broke at sim_time_s={moment};" in case.result[0].message
            elif verdict == "PASS":
                assert kinds == []
            else:
                assert kinds == [Skipped] and case.result[0].message.startswith(verdict)


def test_regenerated_summary_is_identical(real_runs: dict[str, Path], tmp_path: Path) -> None:
    for kind, d in real_runs.items():
        original = json.loads((d / "summary.json").read_text())
        res = _hil("report", str(_mcap(d)), "--out", str(tmp_path / kind), timeout=300)
        assert res.returncode == {"PASS": 0, "FAIL": 1, "INCONCLUSIVE": 2}[original["verdict"]]
        again = json.loads((tmp_path / kind / "summary.json").read_text())
        a, b = _without_generated(original), _without_generated(again)
        diffs = [f"{k}: {a.get(k)!r} != {b.get(k)!r}" for k in sorted(set(a) | set(b))
                 if k != "gates" and a.get(k) != b.get(k)]
        diffs += [f"gates.{g}: {a['gates'].get(g)!r} != {b['gates'].get(g)!r}"
                  for g in sorted(set(a.get("gates", {})) | set(b.get("gates", {})))
                  if a["gates"].get(g) != b["gates"].get(g)]
        assert a == b, f"{kind}: regenerated summary.json differs:\n" + "\n".join(diffs)
        html = (tmp_path / kind / "report.html").read_text()
        assert "agree with the live evaluation" in html


def test_baseline_view_flags_the_regression(real_runs: dict[str, Path], tmp_path: Path) -> None:
    summary = write_reports(_mcap(real_runs["fail"]), tmp_path,
                            baseline=_mcap(real_runs["pass"]))
    changed = summary["baseline"]["changed_gates"]
    assert changed["current_cap"] == {"from": "PASS", "to": "FAIL", "regression": True}
    html = (tmp_path / "report.html").read_text()
    assert '<tr data-gate="current_cap" class="changed">' in html
    for name in summary["gates"]:
        assert (f'<tr data-gate="{name}" class="changed">' in html) == (name in changed)


def test_no_fetchable_reference_in_real_reports(real_runs: dict[str, Path]) -> None:
    for d in real_runs.values():
        text = (d / "report.html").read_text()
        assert fetchable_refs(text) == []
        assert "http://" not in text and "https://" not in text


@needs_chromium
def test_real_reports_in_a_headless_browser(real_runs: dict[str, Path], tmp_path: Path) -> None:
    keep = os.environ.get("HIL_REPORT_ARTIFACTS")
    browser = Chromium(width_px=1366, height_px=900)
    try:
        for kind, d in real_runs.items():
            page = browser.load(d / "report.html")
            assert page.loaded, f"{kind}: load event never fired"
            assert page.foreign_requests == [], page.foreign_requests
            assert page.failed == [], page.failed
            assert page.console_errors == [], page.console_errors
            assert page.exceptions == [], page.exceptions
            heights = browser.evaluate(
                "Array.from(document.querySelectorAll('figure svg'))"
                ".map(s => s.getBoundingClientRect().height)")
            assert len(heights) >= 6 and min(heights) > 100, heights
            rows = browser.evaluate("document.querySelectorAll('#gates tbody tr').length")
            summary = json.loads((d / "summary.json").read_text())
            assert rows == len(summary["gates"])
            top = browser.screenshot(tmp_path / f"{kind}_top.png")
            full = browser.screenshot(tmp_path / f"{kind}_full.png", full_page=True)
            pdf = browser.print_pdf()
            assert pdf[:5] == b"%PDF-" and len(pdf) > 50_000
            for shot in (top, full):
                assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
                assert shot.stat().st_size > 20_000
            if keep:
                Path(keep).mkdir(parents=True, exist_ok=True)
                for f in (top, full):
                    shutil.copy(f, Path(keep) / f.name)
                (Path(keep) / f"{kind}.pdf").write_bytes(pdf)
                shutil.copy(d / "report.html", Path(keep) / f"{kind}_report.html")
    finally:
        browser.close()
