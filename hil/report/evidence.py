"""A run's evidence read back from its MCAP file alone, gates re-evaluated offline.

The summary is rebuilt exactly as the bench builds it live: the records are
streamed from the file (:mod:`hil.mcaplog.stream`, one at a time) to a fresh
:class:`~hil.gates.GateSet` in ``seq`` order and to the plots' compact series and the result
goes through :func:`hil.summary.build_summary`. When the MCAP also holds the
summary the bench computed live, the two are compared; a difference (which
would break the live == offline contract of gates.md) is logged as a warning
and shown on the report's page (summary.json keeps the bench's keys only, so
that a report regenerated from the MCAP gives the same summary.json).

A run that logged its plant state thinned (a scenario's ``[log] state_hz``)
cannot be re-evaluated (the gates need every period): its report shows the
summary the bench stored live, and its plots draw the periods logged.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.records import FrameRecord, PeriodRecord
from hil.report.build import RunEvidence
from hil.report.faultseries import FaultWindows
from hil.report.series import SeriesBuilder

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
    from hil.limitlines import run_thresholds
    from hil.mcaplog.reader import require_end, stream_finished_run
    from hil.summary import build_summary

    stream = stream_finished_run(path)
    gates = GateSet(stream.info)
    info = stream.info
    series = SeriesBuilder(info.icd, thresholds=run_thresholds(info.thresholds))
    windows = FaultWindows(series.icd)
    thinned = info.state_every > 1
    for rec in stream.all_records():  # one pass, one record at a time: bounded memory
        if not thinned:
            gates.on_record(rec)
        windows.add(rec)
        if isinstance(rec, FrameRecord | PeriodRecord):
            series.add(rec)
    end = require_end(path, stream.end)
    label = str(path) if mcap_label is None else mcap_label
    if info.state_every > 1:  # thinned: no re-evaluation, the live summary stands
        if stream.summary is None:
            raise ConfigError(f"{path}: the plant state was logged thinned ([log] state_hz) "
                              "and the file holds no stored summary: nothing to report")
        stored = dict(stream.summary)
        stored["mcap"] = label
        return RunEvidence(summary=stored, metadata=stream.metadata, plant=series.plant(),
                           commands=series.commands(), attachments=dict(stream.attachments),
                           live_agrees=None, state_every=info.state_every,
                           fault_windows=tuple(windows.windows))
    result = gates.finish(end)
    command = stream.metadata.get("controller", {}).get("command", EXTERNAL)
    summary: dict[str, Any] = build_summary(
        stream.info, end, result, dut_command=command,
        firmware_version=series.firmware_version, mcap_path=label)
    agrees = _live_agrees(path, summary, stream.summary)
    return RunEvidence(summary=summary, metadata=stream.metadata, plant=series.plant(),
                       commands=series.commands(), attachments=dict(stream.attachments),
                       live_agrees=agrees, fault_windows=tuple(windows.windows))
