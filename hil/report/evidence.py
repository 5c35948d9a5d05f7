"""A run's evidence read back from its MCAP file alone, gates re-evaluated offline.

The summary is rebuilt exactly as the bench builds it live: the records are
fed to a fresh :class:`~hil.gates.GateSet` in ``seq`` order and the result
goes through :func:`hil.summary.build_summary`. When the MCAP also holds the
summary the bench computed live, the two are compared; a difference (which
would break the live == offline contract of gates.md) is logged as a warning
and shown on the report's page (summary.json keeps the bench's keys only, so
that a report regenerated from the MCAP gives the same summary.json).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.report.build import RunEvidence
from hil.report.series import firmware_version

logger = logging.getLogger(__name__)

EXTERNAL = "external"


def _live_agrees(path: Path, offline: dict[str, Any], live: dict[str, Any] | None) -> bool | None:
    if not live:
        return None
    from hil.summary import compare_summaries

    diffs = compare_summaries(live, offline)
    for line in diffs[:20]:
        logger.warning("%s: live summary != offline re-evaluation: %s", path, line)
    return not diffs


def load_evidence(mcap_path: str | Path, mcap_label: str | None = None) -> RunEvidence:
    """Read ``mcap_path``, re-evaluate every gate, and build the run's summary.

    ``mcap_label`` is the path written into ``summary["mcap"]`` (default: the
    path as given). Raises :class:`ConfigError` for a missing file and
    :class:`McapError` for one that is not a finished run's MCAP.
    """
    path = Path(mcap_path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such MCAP file")
    from hil.gates import GateSet
    from hil.mcaplog.reader import read_finished_run
    from hil.summary import build_summary

    log = read_finished_run(path)
    assert log.end is not None
    gates = GateSet(log.info)
    for rec in log.records():
        gates.on_record(rec)
    result = gates.finish(log.end)
    frames = list(log.frames)
    periods = list(log.periods)
    command = log.metadata.get("controller", {}).get("command", EXTERNAL)
    summary: dict[str, Any] = build_summary(
        log.info, log.end, result, dut_command=command,
        firmware_version=firmware_version(frames, log.info.icd),
        mcap_path=str(path) if mcap_label is None else mcap_label)
    agrees = _live_agrees(path, summary, log.summary)
    return RunEvidence(summary=summary, metadata=log.metadata, periods=periods, frames=frames,
                       attachments=dict(log.attachments), live_agrees=agrees,
                       icd=log.info.icd)
