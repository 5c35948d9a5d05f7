"""hil campaign: the file, its expansion, resuming, crashes as ERROR, the one report, and a
real campaign (sealed LOCKSTEP runs of the reference controller and a fault variant)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
from test_report_browser import CHROMIUM, Chromium

from hil.campaign import execute, report, spec
from hil.errors import ConfigError
from hil.summary_diff import differences

CAMPAIGN = """name = "small"
scenarios = ["en15194_activation"]

[controllers]
reference = "hil-controller"
ignores_enable = "hil-controller --fault ignores-system-enable"

[matrix]
ambient_c = [10.0, 35.0]
"""


def _file(tmp_path: Path, text: str = CAMPAIGN) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_the_matrix_expands_to_readable_run_ids_with_their_scenarios(tmp_path: Path) -> None:
    path = _file(tmp_path, CAMPAIGN.replace("ambient_c = [10.0, 35.0]",
                                            "ambient_c = [10.0, 35.0]\nprofile = ['EU', 'JP']\n"
                                            "grade_scale = [1.5]"))
    c = spec.load(path)
    runs = c.runs()
    assert [r.run_id for r in runs][:2] == [
        "reference/en15194_activation/ambient=10C/profile=EU/grade=x1.5",
        "reference/en15194_activation/ambient=10C/profile=JP/grade=x1.5"]
    assert len(runs) == 2 * 2 * 2
    table = spec.scenario_table(c, runs[1])
    assert table["ambient"]["temperature_c"] == 10.0 and table["profile"] == "JP"
    base = tomllib.loads(Path("scenarios/en15194_activation.toml").read_text())
    assert table["route"]["grade"] == [g * 1.5 for g in base["route"]["grade"]]
    assert table["hmi"] == base["hmi"]  # the rest of the scenario as it is


@pytest.mark.parametrize(("text", "fragment"), [
    (CAMPAIGN.replace('"hil-controller"\n', '"external"\n', 1), "external is refused"),
    (CAMPAIGN.replace("ambient_c", "humidity"), "[matrix.humidity] unknown axis"),
    (CAMPAIGN.replace("ambient_c = [10.0, 35.0]", "payload_kg = [0, 200]"),
     "[matrix.payload_kg] values in 0..150, got 200"),
    (CAMPAIGN.replace('"hil-controller"\n', '"hil-controller --fault \'x"\n', 1),
     "[controllers.reference] not a command line (No closing quotation)"),
    (CAMPAIGN.replace('["en15194_activation"]',
                      '[{ name = "en15194_activation", matrix = { profile = ["XX"] } }]'),
     "[scenarios[0].matrix.profile] one of EU"),
    (CAMPAIGN.replace('["en15194_activation"]', '[{ name = "en15194_activation", x = 1 }]'),
     "[scenarios[0].x] unknown key"),
    (CAMPAIGN.replace('["en15194_activation"]', '["en15194_activation", "en15194_activation"]'),
     "listed twice"),
    (CAMPAIGN.replace("[10.0, 35.0]", "[10.0, 80.0]"), "values in -30..50, got 80.0"),
    (CAMPAIGN.replace("[10.0, 35.0]", "[10.0, 10.0]"), "given twice"),
    (CAMPAIGN.replace('["en15194_activation"]', '["no_such"]'), "no_such"),
    ("colour = 1\n" + CAMPAIGN, "[colour] unknown key"),
    ("name = [", "not valid TOML"),
])
def test_a_bad_campaign_file_names_its_key(tmp_path: Path, text: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        spec.load(_file(tmp_path, text))
    assert fragment in str(err.value), str(err.value)


def test_a_scenario_narrows_the_matrix_for_itself_and_payload_is_an_axis(
        tmp_path: Path) -> None:
    """markets.toml's form: one scenario on its own profiles, the others on the campaign's;
    the payload axis sets the scenario's [vehicle] payload_kg."""
    path = _file(tmp_path, CAMPAIGN.replace(
        '["en15194_activation"]',
        '["en15194_activation", { name = "jis_assist_ratio", matrix = { profile = ["JP"] } }]'
    ).replace("ambient_c = [10.0, 35.0]", "profile = ['EU', 'US1']\npayload_kg = [0.0, 60.0]"))
    c = spec.load(path)
    ids = [r.run_id for r in c.runs() if r.controller_id == "reference"]
    assert ids == [
        "reference/en15194_activation/profile=EU/payload=0kg",
        "reference/en15194_activation/profile=EU/payload=60kg",
        "reference/en15194_activation/profile=US1/payload=0kg",
        "reference/en15194_activation/profile=US1/payload=60kg",
        "reference/jis_assist_ratio/profile=JP/payload=0kg",
        "reference/jis_assist_ratio/profile=JP/payload=60kg"]
    table = spec.scenario_table(c, c.runs()[4])
    assert table["profile"] == "JP" and table["vehicle"] == {"payload_kg": 0.0}
    shipped = spec.load(Path("campaigns/markets.toml"))
    assert {r.overrides["profile"] for r in shipped.runs()
            if r.scenario == "jis_assist_ratio"} == {"JP"}
    assert "payload_kg" in spec.load(Path("campaigns/release.toml")).matrix


def _doc(**gates: dict[str, Any]) -> dict[str, Any]:
    return {"campaign": "c", "runs": [{"id": "r", "verdict": "PASS", "gates": gates}]}


def test_the_baseline_marks_a_worse_verdict_or_a_smaller_margin_and_nothing_else() -> None:
    from hil.campaign.baseline import compare

    def g(verdict: str, margin: float | None = None, label: str = "latency") -> dict[str, Any]:
        return {"verdict": verdict, "margin": margin, "label": label, "key": f"m {margin}"}

    base = _doc(a=g("PASS", 2.0), b=g("PASS", 2.0), c=g("PASS", 2.0), d=g("FAIL", -1.0),
                e=g("PASS", 2.0), f=g("NOT_EXERCISED"), h=g("PASS", 2.0, "other"))
    now = _doc(a=g("PASS", 2.0), b=g("PASS", 1.5), c=g("FAIL", -0.1), d=g("PASS", 0.5),
               e=g("INCONCLUSIVE"), f=g("PASS", 0.1), h=g("PASS", 0.5, "latency"))
    result = compare(now, base)
    assert [(w["gate"], w["why"]) for w in result["worse"]] == [
        ("b", "figure"), ("c", "verdict"), ("e", "verdict")]
    assert result["worse"][0]["was"] == "PASS (m 2.0)" and result["new_runs"] == []
    identical = compare(base, base)
    assert identical["worse"] == []
    errored = {"campaign": "c", "runs": [{"id": "r", "verdict": "ERROR", "gates": {}},
                                         {"id": "new", "verdict": "PASS", "gates": {}}]}
    result = compare(errored, base)
    assert len(result["worse"]) == 7 and {w["now"] for w in result["worse"]} == {"ERROR"}
    assert result["new_runs"] == ["new"] and result["missing_runs"] == []


def test_a_missing_or_broken_baseline_is_a_clear_error(tmp_path: Path) -> None:
    from hil.campaign import baseline

    with pytest.raises(ConfigError, match=r"cannot read .*campaign\.json"):
        baseline.load(tmp_path)
    (tmp_path / "campaign.json").write_text("{not json")
    with pytest.raises(ConfigError, match="is not JSON"):
        baseline.load(tmp_path)
    (tmp_path / "campaign.json").write_text("[]")
    with pytest.raises(ConfigError, match=r"not a campaign\.json"):
        baseline.load(tmp_path)


def test_a_finished_run_is_not_run_again(tmp_path: Path) -> None:
    c = spec.load(_file(tmp_path))
    run = c.runs()[0]
    folder = execute.run_folder(tmp_path / "out", run)
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"verdict": "PASS", "gates": {}}))
    outcome = execute.run_one(c, run, tmp_path / "out")
    assert outcome.resumed and outcome.verdict == "PASS" and outcome.attempts == 0
    assert not (folder / "run.log").exists()  # nothing ran


def test_a_crashing_run_is_retried_once_then_an_error_never_a_verdict(tmp_path: Path) -> None:
    c = spec.load(_file(tmp_path, CAMPAIGN.replace(
        '"hil-controller"\n', '"/nonexistent/controller"\n', 1)))
    run = c.runs()[0]
    outcome = execute.run_one(c, run, tmp_path / "out")
    assert outcome.verdict == "ERROR" and outcome.attempts == 2
    assert "without a verdict" in outcome.problem
    doc = report.build(c, [outcome], tmp_path / "out")
    assert doc["verdict"] == "ERROR" and doc["runs"][0]["gates"] == {}
    suite = ET.parse(tmp_path / "out" / "junit.xml").getroot()[0]
    assert suite.get("errors") == "1" and suite[0].find("error") is not None


SHORT = Path(__file__).parent / "files" / "short_activation.toml"
TWELVE = f"""name = "twelve"
scenarios = ["{SHORT}"]

[controllers]
reference = "hil-controller"
ignores_enable = "hil-controller --fault ignores-system-enable"

[matrix]
ambient_c = [10.0, 20.0, 35.0]
soc_pct = [50.0, 90.0]
"""


def _campaign_cmd(path: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli.main", "campaign", str(path), "--out", str(out),
            *extra]


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 12-run campaign, two at once, SIGKILLed once its second run has finished, then
    started again to its end, and once more."""
    tmp = tmp_path_factory.mktemp("campaign")
    path, out = _file(tmp, TWELVE), tmp / "out"
    cmd = _campaign_cmd(path, out, "--jobs", "2")
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert first.stdout is not None
    lines = []
    for line in first.stdout:
        lines.append(line)
        if line.startswith("[2/12]"):
            break
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=60)
    done_before = {r.run_id for r in spec.load(path).runs()
                   if execute.finished(execute.run_folder(out, r)) is not None}
    resumed = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    return {"path": path, "out": out, "first": "".join(lines), "done_before": done_before,
            "resumed": resumed, "again": again}


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_campaign_of_the_reference_and_a_fault_variant(
        killed_and_resumed: dict[str, Any]) -> None:
    """Twelve sealed LOCKSTEP runs, two at once: the matrix's verdicts are the runs'
    summary.json verdicts and the variant FAILs activation alone; the page opens clean."""
    out = killed_and_resumed["out"]
    proc = killed_and_resumed["resumed"]
    assert proc.returncode == 1, proc.stdout + proc.stderr  # the variant FAILs
    doc = json.loads((out / "campaign.json").read_text())
    assert len(doc["runs"]) == 12 and doc["counts"] == {"PASS": 6, "FAIL": 6}
    for row in doc["runs"]:
        summary = json.loads((out / row["folder"] / "summary.json").read_text())
        assert row["verdict"] == summary["verdict"]
        assert {g: e["verdict"] for g, e in row["gates"].items()} == {
            g: e["verdict"] for g, e in summary["gates"].items()}
        failing = {g for g, e in row["gates"].items() if e["verdict"] == "FAIL"}
        assert failing == ({"activation"} if row["controller"] == "ignores_enable" else set())
        assert (out / row["folder"] / "report.html").exists()
        scenario = tomllib.loads((out / row["folder"] / "scenario.toml").read_text())
        assert scenario["ambient"]["temperature_c"] == row["overrides"]["ambient_c"]
    html = (out / "campaign.html").read_text()
    assert html.count('data-gate="activation"') == 12
    assert ('href="runs/ignores_enable/short_activation/ambient=35C/soc=50%/report.html"'
            in html)
    suites = ET.parse(out / "junit.xml").getroot()
    assert len(suites) == 12
    assert suites[6].get("name") == "ignores_enable/short_activation/ambient=10C/soc=50%"
    assert suites[6].get("failures") == "1" and suites[0].get("failures") == "0"
    if CHROMIUM is not None:  # the page as a reader opens it: nothing fetched, no error
        browser = Chromium()
        try:
            page = browser.load(out / "campaign.html")
            assert page.loaded and page.foreign_requests == [] and page.failed == []
            assert page.console_errors == [] and page.exceptions == []
        finally:
            browser.close()


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_killed_campaign_reruns_only_the_unfinished_runs(
        killed_and_resumed: dict[str, Any]) -> None:
    done_before = killed_and_resumed["done_before"]
    resumed = killed_and_resumed["resumed"].stdout
    assert 2 <= len(done_before) < 12, killed_and_resumed["first"]
    assert resumed.count("already finished") == len(done_before), resumed
    for run_id in done_before:
        assert f"{run_id} (already finished)" in resumed
    again = killed_and_resumed["again"].stdout
    assert again.count("already finished") == 12, again
    assert not list(killed_and_resumed["out"].rglob("run.pid"))  # no run left behind


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_campaign_on_a_local_ray_cluster_gives_the_same_verdicts_and_figures(
        killed_and_resumed: dict[str, Any], tmp_path: Path) -> None:
    """Four of the twelve runs (both controllers, 10 and 35 degC, 50 % SOC: the same ids) as
    Ray tasks on a local cluster (two workers): LOCKSTEP is deterministic, so the summaries
    equal the local executor's, wall-clock figures aside (hil.summary_diff: the
    controller's response latencies, wall times, paths; and the frame counts, which include
    the IDLE handshake)."""
    ray = pytest.importorskip("ray")
    from hil.campaign import rayexec

    four = _file(tmp_path, TWELVE.replace("[10.0, 20.0, 35.0]", "[10.0, 35.0]")
                 .replace("[50.0, 90.0]", "[50.0]"))
    c = spec.load(four)
    assert {r.run_id for r in c.runs()} < {r.run_id for r in spec.load(
        killed_and_resumed["path"]).runs()}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1")
    try:
        outcomes = rayexec.run_all(c, tmp_path / "ray", address="local", write=lambda _: None)
    finally:
        ray.shutdown()
    assert [o.verdict for o in outcomes] == ["PASS", "PASS", "FAIL", "FAIL"]
    local = killed_and_resumed["out"]
    for o in outcomes:
        mine = json.loads((o.folder / "summary.json").read_text())
        theirs = json.loads((execute.run_folder(local, o.run) / "summary.json").read_text())
        # the frame counts include the IDLE handshake's, as long as the controller takes to
        # start (wall time): 1322 or 1323 frames received; on a loaded machine the burst of
        # IDLE answers a slow-starting controller sends can overflow the bench's receive
        # buffer, and the handshake's lost frames leave invalid (skipped-counter) frames
        # in the counts too (seen once with the suite on two workers: 4 of them);
        # differences leaves them out (hil.summary_diff.HANDSHAKE_KEYS)
        diffs = differences(mine, theirs)
        assert diffs == [], (o.run.run_id, diffs)
        assert (o.folder / "report.html").exists() and (o.folder / "scenario.toml").exists()


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_campaign_against_its_baseline(killed_and_resumed: dict[str, Any],
                                         tmp_path: Path) -> None:
    """--baseline on the finished campaign (nothing reruns, the report is rebuilt): against
    itself no gate is worse; against a baseline in which the variant still passed
    activation and a reference run had more margin, exactly those are marked."""
    import shutil

    out = tmp_path / "out"
    shutil.copytree(killed_and_resumed["out"], out)
    same = subprocess.run(_campaign_cmd(killed_and_resumed["path"], out, "--baseline",
                                        str(killed_and_resumed["out"])),
                          capture_output=True, text=True, timeout=600)
    assert "baseline " in same.stdout and ": 0 gates worse" in same.stdout, same.stdout
    assert same.stdout.count("already finished") == 12
    old = tmp_path / "old"
    old.mkdir()
    doc = json.loads((killed_and_resumed["out"] / "campaign.json").read_text())
    first_ref = doc["runs"][0]
    gate = next(g for g, e in first_ref["gates"].items() if e["margin"] is not None)
    first_ref["gates"][gate]["margin"] += 1.0
    for row in doc["runs"]:
        if row["controller"] == "ignores_enable":
            row["gates"]["activation"]["verdict"] = "PASS"
    (old / "campaign.json").write_text(json.dumps(doc))
    proc = subprocess.run(_campaign_cmd(killed_and_resumed["path"], out, "--baseline",
                                        str(old)), capture_output=True, text=True, timeout=600)
    assert ": 7 gates worse" in proc.stdout, proc.stdout
    new = json.loads((out / "campaign.json").read_text())
    marked = {(w["run"], w["gate"], w["why"]) for w in new["baseline"]["worse"]}
    assert marked == {(first_ref["id"], gate, "figure")} | {
        (r["id"], "activation", "verdict") for r in doc["runs"]
        if r["controller"] == "ignores_enable"}
    html = (out / "campaign.html").read_text()
    assert html.count('class="worse"') == 7 and 'id="baseline"' in html
    bad = subprocess.run(_campaign_cmd(killed_and_resumed["path"], out, "--baseline",
                                       str(tmp_path / "nowhere")),
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "cannot read" in bad.stderr, bad.stdout + bad.stderr
