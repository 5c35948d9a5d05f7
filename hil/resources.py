"""Where the bench's shipped data lives: the CAN database and the scenarios.

The repository keeps them at its top level (``dbc/``, ``scenarios/``), where the design
card puts them. An installed bench (``pip install .``, a wheel, a git URL) carries them
as package data, ``hil/data/dbc`` and ``hil/data/scenarios``: ``pyproject.toml`` maps
the two top-level folders onto those packages, so the build copies them in. A source
checkout, or an editable install of it, has no ``hil/data``: the top-level folders
next to the ``hil`` package are used then.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from hil.errors import ConfigError

SHIPPED = ("dbc", "scenarios")
"""The shipped folders, by their name in the repository and under ``hil/data``."""

DEFAULT_DBC_NAME = "ebike.dbc"


def shipped_dir(name: str) -> Path:
    """The folder ``name`` (one of :data:`SHIPPED`) of this installation of the bench."""
    if name not in SHIPPED:
        raise ValueError(f"shipped_dir: {name!r} is not one of {SHIPPED}")
    installed = Path(str(importlib.resources.files("hil"))) / "data" / name
    if installed.is_dir():
        return installed
    checkout = Path(__file__).resolve().parent.parent / name
    if checkout.is_dir():
        return checkout
    raise ConfigError(
        f"the bench's {name}/ folder is missing: looked in {installed} (an installed "
        f"bench) and {checkout} (a source checkout); reinstall the package")


def default_dbc_path() -> Path:
    """The shipped CAN database, ``dbc/ebike.dbc``."""
    return shipped_dir("dbc") / DEFAULT_DBC_NAME


def scenario_dir() -> Path:
    """The folder of the shipped scenarios (``hil run --scenario NAME``)."""
    return shipped_dir("scenarios")
