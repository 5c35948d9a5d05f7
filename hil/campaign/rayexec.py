"""Run a campaign's runs as Ray tasks (``hil campaign --ray ADDRESS``): the same runs as the
local executor (:mod:`hil.campaign.execute`), on a Ray cluster's workers.

Each task is one sealed LOCKSTEP ``hil run`` on its worker, in a temporary folder there
(:func:`hil.campaign.execute.run_in`: the worker needs this package installed, ``unshare``
and ``ip`` for the sealed namespace, and the campaign's binding file at the same path; no
SocketCAN); it returns the folder's files, which the driver writes into
``DIR/runs/<run id>/``. Finished runs are skipped before anything is submitted (resume),
a task that crashed or whose worker was lost is submitted once more, then it is an ERROR.
``ray`` is an optional extra (``pip install .[ray]``); Ray's usage statistics are off
(nothing leaves the machine or the cluster).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.campaign.execute import (
    VERDICT_CODES,
    Outcome,
    Progress,
    binding_path,
    crash,
    finished,
    run_folder,
    run_in,
    scenario_bytes,
)
from hil.campaign.spec import Campaign, Run
from hil.errors import ConfigError


def _ray() -> Any:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install '.[ray]' (or pip install ray)") from None
    return ray


def connect(address: str) -> Any:
    """Connect to the cluster at ``address`` (``auto``: the one ``ray start`` made here;
    ``local``: a new one on this machine, one CPU per core); a session already open
    (``ray.init()`` by the caller) is used as it is."""
    ray = _ray()
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address == "local":  # on loopback: Ray would look for a route to 8.8.8.8 else
            kwargs["_node_ip_address"] = "127.0.0.1"
        else:
            kwargs["address"] = address
        ray.init(**kwargs)
    return ray


def task_run(scenario_toml: bytes, controller: str, binding: str | None
             ) -> tuple[int | None, dict[str, bytes], float]:
    """On a worker: one run in a temporary folder; its exit code, files and wall time."""
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="hil-campaign-") as tmp:
        folder = Path(tmp)
        code = run_in(folder, scenario_toml, controller,
                      Path(binding) if binding is not None else None)
        files = {p.relative_to(folder).as_posix(): p.read_bytes()
                 for p in folder.rglob("*") if p.is_file()}
    return code, files, time.monotonic() - start


def run_all(c: Campaign, out: Path, *, address: str,
            write: Callable[[str], None] = print) -> list[Outcome]:
    """Every run of ``c`` as Ray tasks; outcomes in the campaign's order."""
    ray = connect(address)
    remote = ray.remote(num_cpus=1, max_retries=0)(task_run)
    runs = c.runs()
    progress = Progress(len(runs), write)
    outcomes: dict[str, Outcome] = {}
    pending: dict[Any, tuple[Run, int]] = {}
    binding = binding_path(c)
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))

    def submit(run: Run, attempt: int) -> None:
        ref = remote.remote(scenario_bytes(c, run), run.controller,
                            str(binding) if binding is not None else None)
        pending[ref] = (run, attempt)

    for run in runs:
        done = finished(run_folder(out, run))
        if done is not None:
            outcome = Outcome(run, str(done["verdict"]), run_folder(out, run), 0.0, 0,
                              resumed=True)
            outcomes[run.run_id] = outcome
            progress.finished(outcome, cpus)
        else:
            progress.started()
            submit(run, 1)
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        run, attempt = pending.pop(ready[0])
        folder = run_folder(out, run)
        try:
            code, files, wall_s = ray.get(ready[0])
        except Exception as exc:  # a lost worker, a task that raised: a crash, not a verdict
            code, files, wall_s, problem = None, {}, 0.0, f"Ray task failed: {exc}"
        else:
            problem = crash(code, folder)
        for name, data in files.items():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(data)
        summary = finished(folder)
        if code in VERDICT_CODES and summary is not None:
            outcome = Outcome(run, str(summary["verdict"]), folder, wall_s, attempt)
        elif attempt == 1:
            submit(run, 2)
            continue
        else:
            outcome = Outcome(run, "ERROR", folder, wall_s, attempt, problem=problem)
        outcomes[run.run_id] = outcome
        progress.finished(outcome, cpus)
    return [outcomes[r.run_id] for r in runs]
