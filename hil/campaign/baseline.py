"""``--baseline OLD_DIR``: which gates got worse than in the last accepted campaign.

The baseline is that campaign's ``campaign.json`` (:mod:`hil.campaign.report`). Runs are
matched by id, gates by name. A gate is worse when its verdict ranks lower (PASS and
NOT_EXERCISED, then INCONCLUSIVE, then FAIL; a run that was judged and is now an ERROR has
every gate worse), or when the verdict is the same and its key figure, the same one
(:func:`hil.report.keyfigures.key_line`'s label), has less margin to its threshold. LOCKSTEP
is deterministic, so an unchanged controller gives the same margins to the last digit;
``MARGIN_REL_TOL`` only absorbs the printing of floats. Runs new to this campaign have no
baseline and are listed; baseline runs missing from it are listed too.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hil.errors import ConfigError

RANK = {"PASS": 0, "NOT_EXERCISED": 0, "INCONCLUSIVE": 1, "FAIL": 2, "ERROR": 3}
MARGIN_REL_TOL = 1e-9


@dataclass(frozen=True)
class Worse:
    """One gate of one run that got worse: how it was and how it is."""

    run: str
    gate: str
    why: str  # "verdict" or "figure"
    was: str  # verdict and key figure, as the reports print them
    now: str


def load(folder: str | Path) -> dict[str, Any]:
    """The baseline campaign's campaign.json (a ConfigError naming the file otherwise)."""
    path = Path(folder) / "campaign.json"
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"--baseline: cannot read {path}: {exc.strerror} (give the folder "
                          "of an earlier hil campaign --out)") from None
    except ValueError as exc:
        raise ConfigError(f"--baseline: {path} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("runs"), list):
        raise ConfigError(f"--baseline: {path} is not a campaign.json (no runs list)")
    return doc


def _shown(gate: dict[str, Any] | None) -> str:
    if gate is None:
        return "-"
    key = gate.get("key")
    return f"{gate.get('verdict')}" + (f" ({key})" if key else "")


def _worse_gate(old: dict[str, Any], new: dict[str, Any] | None, run_error: bool) -> str | None:
    if new is None:  # the gate is gone from the run (an ERROR run has no gates)
        return "verdict" if run_error else None
    if RANK.get(str(new.get("verdict")), 3) > RANK.get(str(old.get("verdict")), 3):
        return "verdict"
    if new.get("verdict") != old.get("verdict"):
        return None
    m_old, m_new = old.get("margin"), new.get("margin")
    if m_old is None or m_new is None or old.get("label") != new.get("label"):
        return None
    if m_new < m_old - MARGIN_REL_TOL * max(1.0, abs(m_old)):
        return "figure"
    return None


def compare(now: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """The comparison stored in campaign.json under ``baseline``."""
    old_runs = {r["id"]: r for r in base["runs"] if isinstance(r, dict) and "id" in r}
    new_runs = {r["id"]: r for r in now["runs"]}
    worse: list[Worse] = []
    for run_id, new in new_runs.items():
        old = old_runs.get(run_id)
        if old is None:
            continue
        error = new["verdict"] == "ERROR" and old.get("verdict") != "ERROR"
        for gate, old_gate in (old.get("gates") or {}).items():
            new_gate = new["gates"].get(gate)
            why = _worse_gate(old_gate, new_gate, error)
            if why is not None:
                worse.append(Worse(run_id, gate, why, _shown(old_gate),
                                   "ERROR" if new_gate is None else _shown(new_gate)))
    return {"campaign": base.get("campaign"), "worse": [asdict(w) for w in worse],
            "new_runs": [r for r in new_runs if r not in old_runs],
            "missing_runs": [r for r in old_runs if r not in new_runs]}
