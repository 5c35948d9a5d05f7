"""A campaign file (TOML): the controllers, the scenarios and the matrix of overrides.

Example (``campaigns/release.toml``)::

    name = "release"
    scenarios = ["reference_cycle", "en15194_run_on"]
    binding = "dbc/ebike.binding.toml"       # optional: the bench's own by default

    [controllers]                           # id -> the command the bench starts
    reference = "hil-controller"
    long_run_on = "hil-controller --fault long-run-on"

    [matrix]                                # every combination is one run per scenario
    ambient_c = [10.0, 35.0]                # [ambient] temperature_c
    profile = ["EU"]                        # the market profile
    payload_kg = [0.0, 60.0]                # [vehicle] payload_kg

A scenario may narrow the matrix for itself: ``{ name = "jis_assist_ratio", matrix =
{ profile = ["JP"] } }`` in ``scenarios`` runs that scenario with its own values on the
axes it names (and the campaign's on the others). Axes (each maps to one scenario key,
:data:`AXES`): ``profile``, ``ambient_c``, ``payload_kg`` (the cargo, 60 kg of the plant's
180 kg by default), ``soc_pct``, ``battery_temp_c``, ``motor_temp_c``, ``rider_cp_w`` (the
rider's critical power) and ``grade_scale`` (every route grade times the factor).
:func:`expand` makes the runs, each with a readable id
(``reference/soak_6pct/ambient=35C/payload=0kg``) and its scenario's TOML with the
overrides applied (:func:`scenario_table`). Anything wrong is a
:class:`~hil.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import itertools
import re
import shlex
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.icdmap import PROFILES
from hil.scenario import resolve


def _set(section: str | None, key: str) -> Callable[[dict[str, Any], Any], None]:
    def apply(table: dict[str, Any], value: Any) -> None:
        (table.setdefault(section, {}) if section else table)[key] = value
    return apply


def _scale_grades(table: dict[str, Any], factor: Any) -> None:
    route = table.setdefault("route", {})
    route["grade"] = [float(g) * float(factor) for g in route.get("grade", [0.0])]


# axis -> (how it changes a scenario table, how its value reads in a run id, its values' check)
AXES: dict[str, tuple[Callable[[dict[str, Any], Any], None], str, tuple[float, float] | None]] = {
    "profile": (_set(None, "profile"), "profile={}", None),
    "ambient_c": (_set("ambient", "temperature_c"), "ambient={:g}C", (-30.0, 50.0)),
    "payload_kg": (_set("vehicle", "payload_kg"), "payload={:g}kg", (0.0, 150.0)),
    "soc_pct": (_set("initial", "soc_pct"), "soc={:g}%", (0.0, 100.0)),
    "battery_temp_c": (_set("initial", "battery_temp_c"), "battery={:g}C", (-30.0, 60.0)),
    "motor_temp_c": (_set("initial", "motor_temp_c"), "motor={:g}C", (-30.0, 120.0)),
    "rider_cp_w": (_set("rider", "critical_power_w"), "cp={:g}W", (0.0, 600.0)),
    "grade_scale": (_scale_grades, "grade=x{:g}", (0.0, 3.0)),
}
TOP_KEYS = ("name", "scenarios", "binding", "controllers", "matrix")
ID_PART = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class Run:
    """One run of a campaign: which controller on which scenario with which overrides."""

    run_id: str
    controller_id: str
    controller: str  # the command
    scenario: str
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    name: str
    path: Path
    controllers: dict[str, str]
    scenarios: tuple[str, ...]
    matrix: dict[str, list[Any]]
    binding: str | None = None
    # scenario -> its own values on some axes (``{ name = ..., matrix = {...} }``)
    narrowed: dict[str, dict[str, list[Any]]] = field(default_factory=dict)

    def matrix_for(self, scenario: str) -> dict[str, list[Any]]:
        """The campaign's matrix with the scenario's own values on the axes it names."""
        return {**self.matrix, **self.narrowed.get(scenario, {})}

    def runs(self) -> list[Run]:
        return expand(self)


def _err(path: Path, key: str, problem: str) -> ConfigError:
    return ConfigError(f"{path}: [{key}] {problem}")


def load(path: str | Path) -> Campaign:
    """Read and check a campaign file (see the module docstring)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read campaign file {p}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise _err(p, unknown[0], f"unknown key (valid keys: {', '.join(TOP_KEYS)})")
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not ID_PART.match(name):
        raise _err(p, "name", f"must be a name of letters, digits, _ . -, got {name!r}")
    controllers = data.get("controllers")
    if not isinstance(controllers, dict) or not controllers:
        raise _err(p, "controllers", "must be a table of id = \"command\" (at least one)")
    for cid, cmd in controllers.items():
        if not ID_PART.match(cid):
            raise _err(p, f"controllers.{cid}", "an id of letters, digits, _ . -")
        if not isinstance(cmd, str) or not cmd.strip():
            raise _err(p, f"controllers.{cid}", f"must be a command, got {cmd!r}")
        if cmd.strip() == "external":
            raise _err(p, f"controllers.{cid}", "external is refused: a campaign starts "
                       "its own controller for each run (give its command)")
        try:
            shlex.split(cmd)
        except ValueError as exc:  # an unbalanced quote
            raise _err(p, f"controllers.{cid}", f"not a command line ({exc}): {cmd!r}") from None
    scenarios, narrowed = _scenarios(p, data.get("scenarios"))
    matrix = data.get("matrix", {})
    if not isinstance(matrix, dict):
        raise _err(p, "matrix", "must be a table of axis = [values]")
    checked: dict[str, list[Any]] = {}
    for axis, values in matrix.items():
        checked[axis] = _axis(p, f"matrix.{axis}", axis, values)
    binding = data.get("binding")
    if binding is not None and not isinstance(binding, str):
        raise _err(p, "binding", f"must be a path, got {binding!r}")
    return Campaign(name, p, dict(controllers), scenarios, checked, binding, narrowed)


def _scenarios(p: Path, raw: Any) -> tuple[tuple[str, ...], dict[str, dict[str, list[Any]]]]:
    """``scenarios``: names or files, or ``{ name = ..., matrix = {axis = [values]} }``."""
    if not isinstance(raw, list) or not raw:
        raise _err(p, "scenarios", "must be a list of scenario names or files")
    names: list[str] = []
    narrowed: dict[str, dict[str, list[Any]]] = {}
    for i, entry in enumerate(raw):
        if isinstance(entry, dict):
            unknown = sorted(set(entry) - {"name", "matrix"})
            if unknown:
                raise _err(p, f"scenarios[{i}].{unknown[0]}", "unknown key (name, matrix)")
            name, own = entry.get("name"), entry.get("matrix", {})
            if not isinstance(own, dict):
                raise _err(p, f"scenarios[{i}].matrix", "must be a table of axis = [values]")
            narrowed_here = {axis: _axis(p, f"scenarios[{i}].matrix.{axis}", axis, values)
                             for axis, values in own.items()}
        else:
            name, narrowed_here = entry, {}
        if not isinstance(name, str) or not name:
            raise _err(p, f"scenarios[{i}]", f"must be a scenario name or file, or a table "
                       f"with one (name = ...), got {entry!r}")
        if name in names:
            raise _err(p, f"scenarios[{i}]", f"{name} is listed twice")
        _resolve(p, name)
        names.append(name)
        if narrowed_here:
            narrowed[name] = narrowed_here
    return tuple(names), narrowed


def _resolve(campaign_file: Path, scenario: str) -> Path:
    """A scenario of the campaign: a shipped name, or a file relative to the campaign file."""
    relative = not Path(scenario).is_absolute() and "/" in scenario
    return resolve(str(campaign_file.parent / scenario) if relative else scenario)


def _axis(p: Path, key: str, axis: str, values: Any) -> list[Any]:
    """One axis's values checked; ``key`` is where the file gives them."""
    if axis not in AXES:
        raise _err(p, key, f"unknown axis (axes: {', '.join(AXES)})")
    if not isinstance(values, list) or not values:
        raise _err(p, key, "must be a non-empty list of values")
    bounds = AXES[axis][2]
    for v in values:
        if bounds is None:
            if v not in PROFILES:
                raise _err(p, key, f"one of {', '.join(PROFILES)}, got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, int | float) \
                or not bounds[0] <= v <= bounds[1]:
            raise _err(p, key, f"values in {bounds[0]:g}..{bounds[1]:g}, got {v!r}")
    if len(set(values)) != len(values):
        raise _err(p, key, f"a value given twice: {values}")
    return list(values)


def expand(c: Campaign) -> list[Run]:
    """Every (controller, scenario, combination of its matrix) as a :class:`Run`."""
    runs = []
    for cid, cmd in c.controllers.items():
        for scenario in c.scenarios:
            matrix = c.matrix_for(scenario)
            axes = list(matrix)
            combos = list(itertools.product(*(matrix[a] for a in axes))) if axes else [()]
            for combo in combos:
                overrides = dict(zip(axes, combo, strict=True))
                parts = [cid, Path(scenario).stem] + [AXES[a][1].format(v)
                                                      for a, v in overrides.items()]
                runs.append(Run("/".join(parts), cid, cmd, scenario, overrides))
    return runs


def scenario_table(c: Campaign, run: Run) -> dict[str, Any]:
    """The run's scenario as a TOML table: its file with the run's overrides applied."""
    path = _resolve(c.path, run.scenario)
    table = tomllib.loads(path.read_text())
    for axis, value in run.overrides.items():
        AXES[axis][0](table, value)
    return table


def as_mapping(run: Run) -> Mapping[str, Any]:
    return {"id": run.run_id, "controller": run.controller_id, "command": run.controller,
            "scenario": Path(run.scenario).stem, "overrides": run.overrides}
