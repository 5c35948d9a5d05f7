"""The bench as an installed package: the wheel carries the code, the DBC and the scenarios.

A controller team installs the bench from a wheel or a git URL into its own environment
and runs ``hil`` from its own folders; nothing may depend on a checkout of this
repository being next to the code (``hil/resources.py``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

from hil.resources import SHIPPED, default_dbc_path, scenario_dir

REPO = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.9"


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def test_every_code_package_is_listed_in_pyproject() -> None:
    """The package list is explicit (two packages are mapped folders): no package forgotten."""
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(REPO).parts)
               for top in ("hil", "plant", "control") for p in (REPO / top).rglob("__init__.py")}
    mapped = {f"hil.data.{name}" for name in SHIPPED}
    assert listed - mapped == on_disk
    assert set(_pyproject()["tool"]["setuptools"]["package-dir"]) == mapped


def test_a_checkout_finds_its_top_level_folders() -> None:
    assert default_dbc_path() == REPO / "dbc" / "ebike.dbc"
    assert scenario_dir() == REPO / "scenarios"


def _build_wheel(dest: Path) -> Path:
    """``pip wheel`` of this repository, offline (the dev venv has setuptools and wheel)."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--no-index", "-q", "-w", str(dest), str(REPO)],
                   check=True, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    (wheel,) = dest.glob("ebike_hil-*.whl")
    return wheel


def _fresh_venv(root: Path, wheel: Path) -> Path:
    """A new venv with only the wheel installed; its dependencies seen from this venv.

    The dependencies (JAX and the rest) are not downloaded again: a ``.pth`` line puts
    this interpreter's site-packages on the new venv's path as a plain folder, so its
    ``.pth`` files, among them the editable install of this checkout, are not run, and
    ``hil`` can only come from the wheel.
    """
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True,
                   stdin=subprocess.DEVNULL)
    py = root / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, text=True,
                   stdin=subprocess.DEVNULL)
    fresh_site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path("
                                 "'purelib'))"], check=True, capture_output=True,
                                text=True).stdout.strip()
    (Path(fresh_site) / "dev-venv-deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    return root


@pytest.mark.sealed
@pytest.mark.heavy
def test_the_wheel_installed_in_a_fresh_venv_runs_from_any_folder(tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path / "dist")
    names = zipfile.ZipFile(wheel).namelist()
    assert "hil/data/dbc/ebike.dbc" in names and "hil/data/dbc/ebike.binding.toml" in names
    assert {f"hil/data/scenarios/{p.name}" for p in (REPO / "scenarios").glob("*.toml")} \
        <= set(names)

    venv = _fresh_venv(tmp_path / "venv", wheel)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"

    def run(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(list(argv), cwd=work, env=env, capture_output=True, text=True,
                              timeout=timeout_s, stdin=subprocess.DEVNULL)

    where = run(str(venv / "bin" / "python"), "-c",
                "import hil.resources as r, hil.binding as b; print(r.__file__); "
                "print(r.default_dbc_path()); print(b.default().path)")
    assert where.returncode == 0, where.stderr
    module, dbc, binding = where.stdout.split()
    assert all(Path(p).is_relative_to(venv) for p in (module, dbc, binding))

    dbc_cmd = run("hil", "dbc", "--no-signals")
    assert dbc_cmd.returncode == 0, dbc_cmd.stderr
    assert "BENCH_Wheel" in dbc_cmd.stdout and "Bus load at 500 kbit/s" in dbc_cmd.stdout

    bench = run("hil", "run", "--scenario", "reference_cycle", "--controller", "hil-controller",
                "--interface", "udp_multicast", "--channel", GROUP, "--time-mode", "lockstep",
                "--out", "run", "--quiet", timeout_s=600.0)
    assert bench.returncode == 0, bench.stdout + bench.stderr
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["verdict"] == "PASS"
    assert (work / "run" / "reference_cycle.mcap").is_file()
