"""From a run's evidence (summary, metadata, records) to the report files' contents.

Pure: no file is read or written here (see :func:`hil.report.write_reports`
for that), so the same function renders a live run, a re-read MCAP, or
records a test builds.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.icdmap import IcdMap
from hil.limitlines import thresholds_from_summary
from hil.records import FrameRecord, PeriodRecord
from hil.report.faultseries import FaultWindow
from hil.report.html import BaselineView, render_html
from hil.report.junit import junit_xml
from hil.report.legal import legal_section
from hil.report.plots import all_plots
from hil.report.series import CommandSeries, PlantSeries, SeriesBuilder

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RunEvidence:
    """Everything a report shows about one run: its summary and the series its plots draw."""

    summary: dict[str, Any]
    metadata: Mapping[str, Mapping[str, str]]
    plant: PlantSeries
    commands: CommandSeries
    attachments: Mapping[str, bytes] = field(default_factory=dict)
    live_agrees: bool | None = None  # offline gates == the live summary in the MCAP (None: none)
    state_every: int = 1  # the MCAP holds every n-th period (>1: the live summary, not re-run)
    fault_windows: tuple[FaultWindow, ...] = ()  # around each fault injection (strip plots)

    @classmethod
    def from_records(cls, summary: dict[str, Any], metadata: Mapping[str, Mapping[str, str]],
                     periods: Sequence[PeriodRecord], frames: Sequence[FrameRecord],
                     icd: IcdMap | None = None, **kwargs: Any) -> RunEvidence:
        """From record lists (tests, short runs); ``icd``: the run's binding (None: the
        bench's own ICD)."""
        b = SeriesBuilder(icd)
        for p in periods:
            b.add_period(p)
        for f in frames:
            b.add_frame(f)
        return cls(summary=summary, metadata=metadata, plant=b.plant(), commands=b.commands(),
                   **kwargs)


@dataclass(frozen=True, slots=True)
class RenderedReport:
    html: str
    junit: bytes


def render_report(run: RunEvidence, baseline: RunEvidence | None = None,
                  generated_utc: str = "", hostname: str = "") -> RenderedReport:
    """``report.html`` and ``junit.xml`` of ``run`` (compared with ``baseline`` if given)."""
    summary = run.summary
    plant, cmd = run.plant, run.commands
    th = thresholds_from_summary(summary.get("gates", {}) or {})
    plots = all_plots(plant, cmd, th, str(summary.get("time_mode", "")),
                      summary.get("gates", {}) or {})
    logger.debug("rendered %d plots from %d periods and %d commands", len(plots), len(plant),
                 len(cmd))
    view = (BaselineView(summary=baseline.summary, metadata=baseline.metadata)
            if baseline is not None else None)
    html = render_html(summary, run.metadata, plots, run.attachments, baseline=view,
                       generated_utc=generated_utc, live_agrees=run.live_agrees,
                       state_every=run.state_every, fault_windows=run.fault_windows,
                       legal=legal_section(summary, plant))
    junit = junit_xml(summary, hostname=hostname, timestamp=generated_utc)
    return RenderedReport(html=html, junit=junit)
