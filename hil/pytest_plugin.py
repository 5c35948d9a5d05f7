"""The bench as a pytest plugin (entry point ``pytest11``): a controller team keeps its
acceptance tests in its own repository (``examples/controller_repo/``).

Options: ``--hil-controller CMD`` (the controller the bench starts; default
``hil-controller``, the reference), ``--hil-binding FILE`` (its ICD binding), ``--hil-out
DIR`` (where the runs go; default pytest's temporary folder). The fixture ``hil_run``
runs a scenario (a shipped name or a file) as a sealed LOCKSTEP ``hil run``, with the
campaign overrides (:data:`hil.campaign.spec.AXES`: ``profile``, ``ambient_c`` ...), and
returns a :class:`HilResult`: its verdict, gates and figures, folder and report. Each
run's verdict and key figures become JUnit properties of the test.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest


@dataclass(frozen=True)
class HilResult:
    """One run: ``verdict`` (PASS, FAIL, INCONCLUSIVE, ERROR), ``gates`` (summary.json's
    gate entries: verdict, figures, thresholds), the run's folder and report."""

    scenario: str
    verdict: str
    gates: dict[str, Any]
    folder: Path

    @property
    def report(self) -> Path:
        return self.folder / "report.html"

    def failing(self) -> dict[str, Any]:
        return {g: e for g, e in self.gates.items() if e.get("verdict") != "PASS"
                and e.get("verdict") != "NOT_EXERCISED"}

    def explain(self) -> str:
        """What went wrong, for an assertion message: each gate that did not PASS with its
        key figure (and the moment it broke), and the report's path."""
        from hil.report.keyfigures import key_line

        lines = [f"{self.scenario}: {self.verdict}"]
        for name, entry in self.failing().items():
            key = key_line(name, entry)
            failure = entry.get("failure") or {}
            where = f" at {failure['sim_time_s']:.3f} s" if "sim_time_s" in failure else ""
            what = failure.get("problem", "")
            lines.append(f"  gate {name}: {entry.get('verdict')}{where}"
                         + (f": {key.text()}" if key is not None else "")
                         + (f" ({what})" if what else ""))
        if self.verdict == "ERROR":
            lines.append(f"  the run gave no verdict: see {self.folder / 'run.log'}")
        lines.append(f"  report: {self.report}")
        return "\n".join(lines)


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hil", "the HIL bench (hil_run fixture)")
    group.addoption("--hil-controller", default="hil-controller", metavar="CMD",
                    help="the controller command the bench starts (default: the reference)")
    group.addoption("--hil-binding", default=None, metavar="FILE",
                    help="the controller's ICD binding (default: the bench's own)")
    group.addoption("--hil-out", default=None, metavar="DIR",
                    help="where the runs go (default: pytest's temporary folder)")


def _table(scenario: str, overrides: dict[str, Any]) -> bytes:
    import tomli_w

    from hil.campaign.spec import AXES
    from hil.errors import ConfigError
    from hil.scenario import resolve

    table = tomllib.loads(resolve(scenario).read_text())
    for axis, value in overrides.items():
        if axis not in AXES:
            raise ConfigError(f"hil_run: unknown override {axis!r} (axes: {', '.join(AXES)})")
        AXES[axis][0](table, value)
    return tomli_w.dumps(table).encode()


@pytest.fixture
def hil_run(request: pytest.FixtureRequest, tmp_path: Path,
            record_property: Callable[[str, object], None]) -> Iterator[
        Callable[..., HilResult]]:
    """``hil_run(scenario, **overrides) -> HilResult`` (see the module docstring)."""
    from hil.campaign.execute import finished, run_in

    config = request.config
    out = config.getoption("--hil-out")
    binding = config.getoption("--hil-binding")
    controller = str(config.getoption("--hil-controller"))
    base = Path(out) / re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.name) if out else tmp_path
    count = 0

    def run(scenario: str, **overrides: Any) -> HilResult:
        nonlocal count
        count += 1
        folder = base / f"{Path(scenario).stem}-{count}"
        code = run_in(folder, _table(scenario, overrides), controller,
                      Path(binding) if binding else None)
        summary = finished(folder) if code in (0, 1, 2) else None
        if summary is None:
            result = HilResult(scenario, "ERROR", {}, folder)
        else:
            result = HilResult(scenario, str(summary["verdict"]), summary["gates"], folder)
        _properties(record_property, result)
        return result

    yield run


def _properties(record: Callable[[str, object], None], result: HilResult) -> None:
    from hil.report.keyfigures import key_line

    name = Path(result.scenario).stem
    record(f"hil.{name}.verdict", result.verdict)
    record(f"hil.{name}.report", str(result.report))
    for gate, entry in result.gates.items():
        key = key_line(gate, entry) if entry.get("verdict") in ("PASS", "FAIL") else None
        if key is not None:
            record(f"hil.{name}.{gate}", f"{entry['verdict']}: {key.text()}")

