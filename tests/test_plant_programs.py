"""plant.programs: the traced plant program kept on disk, loaded by the next stepper."""

from __future__ import annotations

import dataclasses
import logging
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from plant import programs
from plant.params import default_params
from plant.realtime import PeriodStepper
from plant.route import Route
from plant.state import initial_state

pytestmark = pytest.mark.heavy  # JAX compilations: not in --fast

AMBIENT_K = 298.15
TICKS = 10
ROUTE = Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03])


@pytest.fixture
def cache(tmp_path: Path) -> Iterator[Path]:
    folder = tmp_path / "programs"
    before = programs.cache_dir()
    programs.use_cache(folder)
    yield folder
    programs.use_cache(before)


def _rows(params: object) -> np.ndarray:
    """Three periods of a current step from rest: every row, as raw bits."""
    stepper = PeriodStepper(params, initial_state(params), TICKS)  # type: ignore[arg-type]
    iq = np.full(TICKS, 25.0)
    rows = [stepper.period(iq, AMBIENT_K, 1.0, 6.0) for _ in range(3)]
    return np.concatenate(rows).view(np.int64)


def _traced(caplog: pytest.LogCaptureFixture) -> int:
    return sum("traced the plant program" in r.getMessage() for r in caplog.records)


def test_the_second_stepper_loads_the_program_and_computes_bit_for_bit_the_same(
        cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="plant.programs")
    params = default_params(ROUTE)
    first = _rows(params)
    files = sorted(cache.glob(f"*{programs.SUFFIX}"))
    assert len(files) == 1 and files[0].name.startswith(f"span{TICKS}-")
    assert _traced(caplog) == 1
    second = _rows(params)
    assert _traced(caplog) == 1  # loaded, not traced again
    assert np.array_equal(first, second)
    programs.use_cache(None)  # and the same as the program traced directly
    assert np.array_equal(first, _rows(params))


def test_a_damaged_file_is_reported_removed_and_made_again(
        cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="plant.programs")
    params = default_params(ROUTE)
    good = _rows(params)
    (path,) = cache.glob(f"*{programs.SUFFIX}")
    path.write_bytes(path.read_bytes()[:1000])  # cut short, as by a full disk
    again = _rows(params)
    assert any("is unusable" in r.getMessage() and r.levelno == logging.WARNING
               for r in caplog.records), [r.getMessage() for r in caplog.records]
    assert _traced(caplog) == 2
    assert np.array_equal(good, again)
    assert len(path.read_bytes()) > 1000  # written whole again


def test_every_parameter_is_in_the_key() -> None:
    params = default_params(ROUTE)
    args = (np.zeros(3), np.zeros((2, 6)))
    key = programs.program_key("span10", params, args)
    assert programs.program_key("span10", default_params(ROUTE), args) == key
    heavier = dataclasses.replace(params, vehicle=dataclasses.replace(
        params.vehicle, mass_kg=np.nextafter(params.vehicle.mass_kg, 1e9)))  # one ulp
    other_route = default_params(Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.02]))
    keys = {
        programs.program_key("span10", heavier, args),
        programs.program_key("span10", other_route, args),
        programs.program_key("span1", params, args),
        programs.program_key("span10", params, (np.zeros(4), np.zeros((2, 6)))),
        programs.program_key("span10", params, (np.zeros(3, np.float32), np.zeros((2, 6)))),
    }
    assert key not in keys and len(keys) == 5
    with pytest.raises(TypeError, match="cannot key a traced program on a object"):
        programs.program_key("span10", object(), args)


def test_a_folder_that_cannot_be_written_leaves_the_run_uncached(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    before = programs.cache_dir()
    programs.use_cache(blocked / "programs")
    try:
        rows = _rows(default_params(ROUTE))
    finally:
        programs.use_cache(before)
    assert rows.shape == (3 * TICKS, rows.shape[1])
    assert any("cannot keep the traced plant program" in r.getMessage()
               for r in caplog.records)
    assert blocked.read_text() == "not a folder"


def test_without_flatbuffers_the_run_traces_and_keeps_nothing(
        cache: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "flatbuffers", None)  # import flatbuffers: ImportError
    rows = _rows(default_params(ROUTE))
    assert rows.shape == (3 * TICKS, rows.shape[1])
    assert any("flatbuffers package is not installed" in r.getMessage()
               for r in caplog.records)
    assert not cache.exists()


def test_a_damaged_file_that_cannot_be_removed_is_traced_around(
        cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    """An immutable damaged file (``chattr +i``: not even root may remove or replace it):
    the stepper warns, traces, computes the same bits, and does not fail."""
    import shutil
    import subprocess

    params = default_params(ROUTE)
    good = _rows(params)
    (path,) = cache.glob(f"*{programs.SUFFIX}")
    path.write_bytes(path.read_bytes()[:1000])
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(path)],
                                        capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here (needs root and a file system with it)")
    try:
        caplog.set_level(logging.DEBUG, logger="plant.programs")
        again = _rows(params)
        assert path.read_bytes()[:1000] == path.read_bytes() and len(path.read_bytes()) == 1000
    finally:
        subprocess.run([chattr, "-i", str(path)], check=True)
    assert np.array_equal(good, again)
    messages = [r.getMessage() for r in caplog.records]
    assert any("is unusable" in m for m in messages), messages
    assert any("cannot keep the traced plant program" in m for m in messages), messages
