"""Controller acceptance reports from a run's MCAP: report.html, junit.xml, summary.json.

``write_reports(mcap_path, out_dir, baseline=None)`` is what ``hil report``
and the end of every ``hil run`` call. It reads the MCAP alone (so any run
can be re-reported), re-evaluates every gate offline, and writes the three
files. Each file is written to a temporary name and renamed into place, so
a failure leaves the previous reports untouched and no half-written file.

summary.json follows the schema of gates.md, built by
:func:`hil.summary.build_summary`; this package adds ``generated_utc`` (when
the reports were made; the only key that differs when a finished run's
report is regenerated) and, with a baseline, ``baseline`` (its MCAP, its
verdict, and the gates whose verdict changed).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.jsonvalues import json_clean
from hil.report.build import RenderedReport, RunEvidence, render_report
from hil.report.compare import changed_gates

__all__ = ["GENERATED_KEY", "REPORT_FILES", "RunEvidence", "render_report", "write_rendered",
           "write_reports"]

logger = logging.getLogger(__name__)

REPORT_FILES = ("report.html", "junit.xml", "summary.json")
GENERATED_KEY = "generated_utc"


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _prepare_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir}: exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_dir}: cannot create the directory: {exc}") from exc


def summary_json(summary: dict[str, Any]) -> bytes:
    """summary.json bytes: strict JSON (NaN -> null), sorted keys, 2-space indent."""
    return (json.dumps(json_clean(summary), indent=2, sort_keys=True, allow_nan=False)
            + "\n").encode()


def write_rendered(out_dir: Path, summary: dict[str, Any], rendered: RenderedReport) -> None:
    """Write the three report files into ``out_dir`` (which must exist)."""
    _atomic_write(out_dir / "report.html", rendered.html.encode())
    _atomic_write(out_dir / "junit.xml", rendered.junit)
    _atomic_write(out_dir / "summary.json", summary_json(summary))


def write_reports(mcap_path: str | Path, out_dir: str | Path,
                  baseline: str | Path | None = None) -> dict[str, Any]:
    """Write report.html, junit.xml and summary.json for the run in ``mcap_path``.

    ``baseline``: the MCAP of another run to compare with (a column of its
    figures, and the gates whose verdict changed). Returns the summary dict
    as written to summary.json. Raises :class:`~hil.errors.ConfigError` for
    a missing file or an unusable ``out_dir`` and :class:`~hil.errors.McapError`
    for a file that is not a finished run's MCAP; nothing is written then.
    """
    from hil.report.evidence import load_evidence

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    run = load_evidence(mcap_path)
    base = load_evidence(baseline) if baseline is not None else None
    generated = datetime.now(UTC).isoformat(timespec="seconds")
    summary = dict(run.summary)
    summary[GENERATED_KEY] = generated
    if base is not None:
        summary["baseline"] = {
            "mcap": base.summary.get("mcap"),
            "verdict": base.summary.get("verdict"),
            "scenario": base.summary.get("scenario"),
            "dut": base.summary.get("dut"),
            "changed_gates": changed_gates(run.summary, base.summary),
        }
    run = RunEvidence(summary=summary, metadata=run.metadata, plant=run.plant,
                      commands=run.commands, attachments=run.attachments,
                      live_agrees=run.live_agrees, state_every=run.state_every,
                      fault_windows=run.fault_windows)
    rendered = render_report(run, base, generated_utc=generated, hostname=socket.gethostname())
    _prepare_out_dir(out)
    write_rendered(out, summary, rendered)
    logger.info("reports for %s (%s) written to %s", mcap_path, summary.get("verdict"), out)
    return summary
