"""hil.report end to end on record-built runs: MCAP written by the real RunLogWriter, gates
re-evaluated by the real GateSet, then report.html checked against summary.json.

The runs here are built from records in the test (a bike that accelerates through
25 km/h; the "over-cap" variant requests and carries 35 A), so these tests need no
plant and no controller process; ``tests/test_report.py`` does the same checks on the
MCAP files of real ``hil run`` runs.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from hil.errors import ConfigError, McapError
from hil.jsonvalues import json_clean
from hil.mcaplog.writer import RunLogWriter
from hil.records import DIRECTION_RX, DIRECTION_TX, FrameRecord, PeriodRecord, RunEnd, RunInfo
from hil.report import REPORT_FILES, write_reports
from hil.report.keyfigures import key_line, requirement
from hil.report.values import format_value

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

PERIOD_S = 0.01
TX_IDS = {0x200: "BENCH_Wheel", 0x201: "BENCH_Pedal", 0x202: "BENCH_Motor", 0x2F0: "BENCH_Clock"}


# ------------------------------------------------------------------ a record-built run
def _frame(seq: int, t: float, direction: str, can_id: int, message: str,
           signals: dict[str, float], counter: int) -> FrameRecord:
    signals = {f"{message}_Counter": float(counter % 16), **signals}
    return FrameRecord(seq=seq, sim_time_s=t, wall_time_ns=int(t * 1e9) + seq,
                       direction=direction, arbitration_id=can_id, is_extended_id=False,
                       is_error_frame=False, is_remote_frame=False, dlc=8, data=bytes(8),
                       message=message, signals=signals)


def synthetic_records(duration_s: float = 12.0, over_cap: bool = False
                      ) -> tuple[list[FrameRecord | PeriodRecord], RunEnd]:
    """A run through the 25 km/h cutoff: 18 km/h rising 1 km/h per s, then coasting at 27."""
    out: list[FrameRecord | PeriodRecord] = []
    seq = 0
    n = round(duration_s / PERIOD_S)
    cutoff = False
    crossing_s = 0.0
    iq_assist = 35.0 if over_cap else 20.0
    prev_speed = 18.0
    for k in range(n):
        t0, t1 = k * PERIOD_S, (k + 1) * PERIOD_S
        for can_id, name in TX_IDS.items():
            seq += 1
            sig = {"RunState": 1.0, "SimTime": t0 * 1000} if name == "BENCH_Clock" else {}
            out.append(_frame(seq, t0, DIRECTION_TX, can_id, name, sig, k))
        speed = min(18.0 + t1, 27.0)
        cross_t = cross_v = math.nan
        if prev_speed < 25.0 <= speed:
            cross_t = t0 + (25.0 - prev_speed) / (speed - prev_speed) * PERIOD_S
            cross_v = 25.0
        # the controller answers within the period; it sees the speed of the last period
        if prev_speed >= 25.0:
            cutoff = True
        state, iq_req = (2, 0.0) if cutoff else (1, iq_assist)
        seq += 1
        out.append(_frame(seq, t0 + 0.002, DIRECTION_RX, 0x110, "MCU_Command",
                          {"AssistState": float(state), "IqRequest": iq_req,
                           "AssistTorqueRequest": iq_req * 0.42, "DerateFactor": 1.0,
                           "ClockCounterEcho": float(k % 16)}, k))
        if k % 10 == 0:
            seq += 1
            out.append(_frame(seq, t0 + 0.003, DIRECTION_RX, 0x111, "MCU_Status",
                              {"FaultCode": 0.0, "SpeedEstimate": speed,
                               "FirmwareVersion": 258.0}, k // 10))
        if not math.isnan(cross_t):
            crossing_s = cross_t
        # the current loop follows the request; after the cutoff it decays (tau 20 ms)
        iq = iq_assist * math.exp(-(t1 - crossing_s) / 0.02) if cutoff else iq_req
        seq += 1
        out.append(PeriodRecord(
            seq=seq, sim_time_s=t1, speed_kmh=speed, position_m=speed / 3.6 * t1, grade=0.0,
            motor_torque_nm=0.42 * iq * 2.5, motor_torque_peak_abs_nm=abs(0.42 * iq * 2.5),
            iq_a=iq, iq_peak_abs_a=abs(iq), iq_ref_a=iq_req, motor_speed_rpm=speed * 40,
            pedal_torque_nm=20.0, cadence_rpm=70.0, case_temp_k=300.0 + t1,
            winding_temp_k=305.0 + 2 * t1, pack_temp_k=298.5, ambient_temp_k=298.15,
            soc_pct=90.0 - 0.01 * t1, pack_voltage_v=48.0 - 0.02 * iq, pack_current_a=iq * 0.5,
            safe_state=False, cross_up_time_s=cross_t, cross_up_speed_kmh=cross_v,
            tick_lateness_ns=tuple(20_000 + 1_000 * ((k * 10 + j) % 7) for j in range(10))))
        prev_speed = speed
    end = RunEnd(seq=seq + 1, sim_time_s=n * PERIOD_S, wall_duration_s=3.25,
                 frames_rx=sum(1 for r in out if isinstance(r, FrameRecord)
                               and r.direction == DIRECTION_RX),
                 frames_tx=sum(1 for r in out if isinstance(r, FrameRecord)
                               and r.direction == DIRECTION_TX),
                 frames_dropped=0, overruns=0, stop_reason="completed")
    return out, end


SCENARIO_TOML = b'name = "synthetic_cutoff"\nduration_s = 12.0\n'
REQUIRED = ("cutoff_command", "cutoff_torque", "current_cap", "e2e_integrity")


def write_synthetic_mcap(path: Path, over_cap: bool = False, command: str = "hil-controller",
                         with_summary: bool = True) -> Path:
    records, end = synthetic_records(over_cap=over_cap)
    info = RunInfo(scenario="synthetic_cutoff", time_mode="LOCKSTEP", time_scale=1,
                   tick_hz=1000.0, duration_s=12.0, required_gates=REQUIRED, thresholds={})
    metadata = {
        "scenario": {"name": "synthetic_cutoff", "path": "scenarios/synthetic_cutoff.toml",
                     "sha256": "5" * 64},
        "dbc": {"path": "dbc/ebike.dbc", "version": "1.0", "sha256": "d" * 64},
        "bench": {"version": "0.1.0"},
        "controller": {"command": command},
        "time_mode": {"mode": "LOCKSTEP", "scale": "1"},
        "host": {"hostname": "testhost", "started_utc": "2026-12-12T10:00:00+00:00"},
    }
    w = RunLogWriter(path, metadata=metadata,
                     attachments=[("synthetic_cutoff.toml", "application/toml", SCENARIO_TOML)])
    w.start(info)
    for r in records:
        if isinstance(r, FrameRecord):
            w.write_frame(r)
        else:
            w.write_period(r)
    summary = None
    if with_summary:
        from hil.gates import GateSet
        from hil.summary import build_summary

        gs = GateSet(info)
        for r in records:
            gs.on_record(r)
        summary = build_summary(info, end, gs.finish(end), dut_command=command,
                                firmware_version=258, mcap_path=str(path))
    w.finish(end, summary)
    return path


# ------------------------------------------------------------------ page inspection
class PageParser(HTMLParser):
    """Collects gate rows and every reference the browser could fetch."""

    FETCH_ATTRS = frozenset({"src", "href", "xlink:href", "srcset", "poster", "data",
                             "action", "formaction", "background", "manifest", "ping"})

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.refs: list[tuple[str, str, str]] = []
        self.ids: list[str] = []
        self.gates: dict[str, dict[str, Any]] = {}
        self._row: str | None = None
        self._cell: str | None = None
        self._in_style = False
        self.styles: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        for k, v in a.items():
            if k in self.FETCH_ATTRS:
                self.refs.append((tag, k, v))
            if k == "style":
                self.styles.append(v)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "style":
            self._in_style = True
        if tag == "tr" and "data-gate" in a:
            self._row = a["data-gate"]
            self.gates[self._row] = {"text": {}}
        if tag == "td" and self._row is not None:
            cls = a.get("class", "")
            self._cell = cls
            if cls == "figures":
                self.gates[self._row]["figures"] = json.loads(a["data-figures"])

    def handle_endtag(self, tag: str) -> None:
        if tag == "style":
            self._in_style = False
        if tag == "tr":
            self._row = None
        if tag == "td":
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.styles.append(data)
        if self._row is not None and self._cell:
            texts = self.gates[self._row]["text"]
            texts[self._cell] = texts.get(self._cell, "") + data


def fetchable_refs(html_text: str) -> list[str]:
    """Every attribute or CSS reference the browser would fetch (not #fragment, not data:)."""
    p = PageParser()
    p.feed(html_text)
    out = [f"{tag}[{attr}]={v}" for tag, attr, v in p.refs
           if not v.startswith("#") and not v.startswith("data:")]
    for css in p.styles:
        out += [f"css url({u})" for u in re.findall(r"url\(\s*['\"]?([^)'\"]+)", css)
                if not u.startswith("#") and not u.startswith("data:")]
        out += [f"css @import {u}" for u in re.findall(r"@import\s+([^;]+)", css)]
    return out


def parse_page(path: Path) -> PageParser:
    p = PageParser()
    p.feed(path.read_text())
    return p


def check_report_dir(out: Path) -> dict[str, Any]:
    """The checks every report must pass, on real or record-built runs alike."""
    for name in REPORT_FILES:
        assert (out / name).is_file(), f"{name} missing"
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    page_text = (out / "report.html").read_text()
    page = parse_page(out / "report.html")
    assert set(page.gates) == set(summary["gates"]), "gate table != summary.json gates"
    for name, g in summary["gates"].items():
        row = page.gates[name]
        assert row["text"]["verdict"].strip() == g["verdict"].replace("_", " "), name
        assert row["figures"] == json_clean(g["figures"]), f"{name}: figures differ"
        shown = row["text"]["figures"]
        for key, value in g["figures"].items():
            if isinstance(value, int | float | str) and not isinstance(value, bool):
                assert key in shown and format_value(value) in shown, (name, key)
        for key, value in g["thresholds"].items():
            assert key in row["text"]["thresholds"], (name, key)
            assert format_value(value) in row["text"]["thresholds"], (name, key)
        # the row leads with the requirement in words and the key figure with its margin
        lead = row["text"]["requirement"]
        assert requirement(name) and requirement(name) in lead, name
        line = key_line(name, g)
        if g["verdict"] in ("PASS", "FAIL"):  # a decided gate always has its key figure
            assert line is not None, (name, g["figures"])
        if line is not None:
            assert line.text() in lead, (name, lead)
        if g["verdict"] == "FAIL":
            assert "broke at" in lead, f"{name}: FAIL without the moment it broke"
            assert format_value(g["failure"]["sim_time_s"]) in lead
    assert fetchable_refs(page_text) == []
    assert "http://" not in page_text and "https://" not in page_text
    assert len(page.ids) == len(set(page.ids)), "duplicate element ids across plots"
    assert summary["verdict"] in page_text[:5000]
    return summary


# ------------------------------------------------------------------ tests
@pytest.fixture(scope="module")
def synthetic_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    d = tmp_path_factory.mktemp("synthetic")
    yield {"pass": write_synthetic_mcap(d / "pass.mcap"),
           "fail": write_synthetic_mcap(d / "fail.mcap", over_cap=True,
                                        command="hil-controller --fault over-cap")}


def test_pass_and_fail_reports_match_summary(synthetic_runs: dict[str, Path],
                                             tmp_path: Path) -> None:
    verdicts = {}
    for kind, mcap in synthetic_runs.items():
        returned = write_reports(mcap, tmp_path / kind)
        summary = check_report_dir(tmp_path / kind)
        assert returned == summary
        verdicts[kind] = summary["gates"]["current_cap"]["verdict"]
        assert summary["dut"]["firmware_version"] == 258
    assert verdicts == {"pass": "PASS", "fail": "FAIL"}
    fail = json.loads((tmp_path / "fail" / "summary.json").read_text())
    assert fail["verdict"] == "FAIL"
    html = (tmp_path / "fail" / "report.html").read_text()
    assert "hil-controller --fault over-cap" in html
    assert "5" * 64 in html and "d" * 64 in html  # scenario and DBC hashes
    assert "testhost" in html and "2026-12-12T10:00:00+00:00" in html


def test_page_has_every_plot_with_a_caption(synthetic_runs: dict[str, Path],
                                            tmp_path: Path) -> None:
    write_reports(synthetic_runs["pass"], tmp_path)
    html = (tmp_path / "report.html").read_text()
    for key in ("speed", "cutoff_torque", "temperatures", "derating", "battery", "lateness"):
        m = re.search(rf'<figure id="plot-{key}">(.*?)</figure>', html, re.S)
        assert m, f"plot {key} missing"
        assert "<svg" in m.group(1), f"plot {key} has no inline SVG"
        assert re.search(r"<figcaption>.*Read:", m.group(1), re.S), f"{key}: no reading hint"
    assert 'id="energy"' in html
    assert "crossing at" in html  # one panel per cutoff


def test_regenerating_gives_the_same_summary(synthetic_runs: dict[str, Path],
                                             tmp_path: Path) -> None:
    a = write_reports(synthetic_runs["fail"], tmp_path / "a")
    b = write_reports(synthetic_runs["fail"], tmp_path / "b")
    a.pop("generated_utc")
    b.pop("generated_utc")
    assert a == b
    live = json.loads(json.dumps(a))
    assert "offline" not in json.dumps(sorted(live))  # no report-only keys sneak in


def test_offline_gates_agree_with_the_live_summary_in_the_file(
        synthetic_runs: dict[str, Path], tmp_path: Path) -> None:
    write_reports(synthetic_runs["pass"], tmp_path)
    assert "agree with the live evaluation" in (tmp_path / "report.html").read_text()


def test_baseline_flags_changed_verdicts(synthetic_runs: dict[str, Path],
                                         tmp_path: Path) -> None:
    summary = write_reports(synthetic_runs["fail"], tmp_path, baseline=synthetic_runs["pass"])
    changed = summary["baseline"]["changed_gates"]
    assert changed["current_cap"] == {"from": "PASS", "to": "FAIL", "regression": True}
    page = parse_page(tmp_path / "report.html")
    html = (tmp_path / "report.html").read_text()
    row = re.search(r'<tr data-gate="current_cap" class="changed">(.*?)</tr>', html, re.S)
    assert row, "changed gate not flagged"
    assert "changed: PASS" in row.group(1) and "(regression)" in row.group(1)
    unchanged = [n for n in summary["gates"] if n not in changed]
    assert unchanged, "expected some gates to keep their verdict"
    for n in unchanged:
        assert f'<tr data-gate="{n}" class="changed">' not in html
    assert "baseline-figures" in html and len(page.gates) == len(summary["gates"])


def test_bad_inputs_give_clear_errors_and_lose_nothing(synthetic_runs: dict[str, Path],
                                                       tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_reports(synthetic_runs["pass"], out)
    before = {n: (out / n).read_bytes() for n in REPORT_FILES}
    with pytest.raises(ConfigError, match="no such MCAP"):
        write_reports(tmp_path / "missing.mcap", out)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an MCAP file at all" * 10)
    with pytest.raises(McapError, match="not an MCAP"):
        write_reports(junk, out)
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(synthetic_runs["pass"].read_bytes()[:5000])
    with pytest.raises(McapError, match="hil recover"):
        write_reports(truncated, out)
    with pytest.raises(McapError):
        write_reports(synthetic_runs["pass"], out, baseline=junk)
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    with pytest.raises(ConfigError, match="not a directory"):
        write_reports(synthetic_runs["pass"], a_file)
    assert a_file.read_text() == "keep me"
    assert {n: (out / n).read_bytes() for n in REPORT_FILES} == before
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES), "temp file left"


def test_values_are_escaped(tmp_path: Path) -> None:
    mcap = write_synthetic_mcap(tmp_path / "x.mcap",
                                command="ctl --name '<script>alert(1)</script>'")
    write_reports(mcap, tmp_path / "out")
    html = (tmp_path / "out" / "report.html").read_text()
    assert "<script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html


def test_fetchable_refs_sees_what_a_browser_would_fetch() -> None:
    """The reference check itself can fail: each of these would be a fetch."""
    bad = ('<img src="http://x/a.png"><link rel="stylesheet" href="https://x/s.css">'
           '<svg><image href="//x/i.png"/></svg><div style="background:url(http://x/b)"></div>'
           '<style>@import "https://x/f.css"; p{background:url(x.png)}</style>')
    refs = fetchable_refs(bad)
    assert len(refs) == 6, refs
    ok = ('<svg><use href="#m1"/><rect style="clip-path:url(#c1)"/></svg>'
          '<img src="data:image/png;base64,AAAA">')
    assert fetchable_refs(ok) == []


def test_energy_audit_table_groups_the_plant_terms() -> None:
    from hil.report.html import render_html
    from plant.audit import ALL_TERMS, audit_table

    energy = {f"e_{t}_j": 0.0 for t in ALL_TERMS}
    energy.update(e_human_j=6000.0, e_battery_terminal_j=4000.0, e_aero_j=5000.0,
                  e_rolling_j=2000.0, e_motor_copper_j=900.0, e_kinetic_translational_j=2099.0,
                  e_grade_j=0.0)
    audit = audit_table(energy)  # residual 1 J of 10 kJ in: 0.01 %
    html = render_html({"energy_audit": audit, "gates": {"energy_audit": {
        "thresholds": {"closure_max_pct": 0.05}}}}, {}, [])
    table = re.search(r'<table id="energy-table">(.*?)</table>', html, re.S)
    assert table
    rows = re.findall(r"<tr( class=\"subtotal\")?><td>(.*?)</td><td>(.*?)</td>"
                      r'<td class="num">(.*?)</td><td class="num">(.*?)</td></tr>', table.group(1))
    by_key = {key: (bool(sub), value, share) for sub, _group, key, value, share in rows}
    assert by_key["energy_in_j"] == (True, "10000", "100.000 %")
    assert by_key["aero_j"] == (False, "5000", "50.000 %")
    assert by_key["residual_j"] == (True, "1", "0.010 %")
    assert "terms" not in by_key
    groups = [g for _s, g, *_ in rows if g]
    assert groups[:5] == ["Energy in", "Energy out", "Stored energy (change over the run)",
                          "Balance", "Reported outside the balance"]
    assert "0.01 %</strong> (limit 0.05 %)" in html


@pytest.mark.slow
def test_soak_length_run_renders_in_bounded_size() -> None:
    """1800 s at 100 Hz (180,000 periods) with a controller flickering DERATE/ENABLED."""
    import time

    from hil.report.build import RunEvidence, render_report

    n = 180_000
    periods = [PeriodRecord(
        seq=2 * i + 1, sim_time_s=(i + 1) * 0.01, speed_kmh=14.0 + (i % 500) / 100,
        position_m=0.0, grade=0.06, motor_torque_nm=10.0, motor_torque_peak_abs_nm=10.0,
        iq_a=20.0, iq_peak_abs_a=20.0 + (30.0 if i == 123_456 else 0.0), iq_ref_a=20.0,
        motor_speed_rpm=0.0, pedal_torque_nm=0.0, cadence_rpm=0.0,
        case_temp_k=300.0 + i / 3000, winding_temp_k=330.0 + i / 3000, pack_temp_k=300.0,
        ambient_temp_k=298.0, soc_pct=90.0, pack_voltage_v=48.0, pack_current_a=0.0,
        safe_state=False, tick_lateness_ns=(1000,) * 10) for i in range(n)]
    frames = [_frame(2 * i, (i + 1) * 0.01, DIRECTION_RX, 0x110, "MCU_Command",
                     {"AssistState": 3.0 if (i // 7) % 2 else 1.0, "IqRequest": 20.0}, i)
              for i in range(n)]
    t0 = time.monotonic()
    r = render_report(RunEvidence.from_records({"verdict": "PASS", "gates": {}}, {},
                                               periods, frames))
    took_s = time.monotonic() - t0
    assert len(r.html) < 1_500_000, f"{len(r.html)} bytes"
    print(f"soak-length report rendered in {took_s:.1f} s, {len(r.html)} bytes")  # a figure,
    # not a bound: render speed is shown by its figure, the size bound above is the check
    m = re.search(r'<figure id="plot-derating">(.*?)</figure>', r.html, re.S)
    case_k = 300.0 + 123_456 / 3000
    excess_a = 50.0 - (28.57 * min(1.0, max(0.0, (360.0 - case_k) / 20.0)) + 0.5)
    assert m and f"Largest excess over the envelope in this run: {excess_a:+.3f} A" in m.group(1)
