"""hil.gates.sample.Sample: numpy's percentiles bit for bit, spilled to a file or not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.gates.sample import Sample

QS = [0.0, 1.0, 25.0, 50.0, 90.0, 99.0, 99.9, 100.0]


def _sample(values: np.ndarray, buffer_values: int) -> Sample:
    # sort_values small: the spilled samples are narrowed by histogram passes, not sorted
    s = Sample(buffer_values=buffer_values, sort_values=8)
    for v in values.tolist():
        s.append(v)
    return s


def _numpy(values: np.ndarray) -> list[float]:
    return [float(v) for v in np.percentile(values, QS)]


def _datasets() -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(20261216)
    t = np.cumsum(np.full(20_000, 0.01))  # LOCKSTEP command times: periods of 0.01 +- ulps
    return [
        ("normal", rng.normal(0.01, 0.002, 5_000)),
        ("lockstep periods", np.diff(t)),
        ("few values", rng.choice([0.009, 0.01, 0.011], 7_001)),
        ("one value", np.full(3_000, 0.01)),
        ("skewed", rng.lognormal(0.0, 4.0, 4_000)),
        ("currents", np.abs(rng.normal(10.0, 8.0, 6_000)).round(3)),
        ("negative and positive", rng.normal(0.0, 1e-6, 2_001)),
        ("tiny", np.array([3.0, 1.0])),
        ("subnormal spread", np.array([0.0, 5e-324] * 50)),
        ("huge spread", np.array([-1e308, 1e308, 0.0] * 50)),
        ("ulps", 1.0 + np.arange(300) * np.finfo(np.float64).eps),
        ("single", np.array([42.0])),
    ]


@pytest.mark.parametrize("buffer_values", [1, 64, 10_000, 1_000_000])  # the last: numpy
@pytest.mark.parametrize(("name", "values"), _datasets(), ids=[n for n, _ in _datasets()])
def test_percentiles_equal_numpy_bit_for_bit(name: str, values: np.ndarray,
                                             buffer_values: int) -> None:
    s = _sample(values, buffer_values)
    assert len(s) == values.size
    assert s.percentiles(QS) == _numpy(values)
    assert s.min() == min(values.tolist())


def test_a_spilled_sample_keeps_only_its_buffer_in_memory() -> None:
    s = _sample(np.arange(10_000, dtype=np.float64), 100)
    assert len(s._buf) < 100  # the rest is in the file
    assert s._file is not None
    assert s.percentiles([50.0]) == [4999.5]
    s.close()


def test_empty_and_nan() -> None:
    assert Sample().percentiles([50.0, 99.0]) == [None, None]
    assert Sample().min() is None
    values = np.array([1.0, math.nan, 3.0] * 50)
    s = _sample(values, 16)
    with np.errstate(invalid="ignore"):
        expected = np.percentile(values, [50.0])
    assert math.isnan(expected[0]) and all(math.isnan(v) for v in s.percentiles([50.0]))


def test_infinities_fall_back_to_numpy_on_the_lot() -> None:
    values = np.array([1.0, math.inf, 2.0, -math.inf] * 40)
    s = _sample(values, 16)
    with np.errstate(invalid="ignore"):
        expected = [float(v) for v in np.percentile(values, QS)]
        got = s.percentiles(QS)
    assert [str(v) for v in got] == [str(v) for v in expected]


def test_a_bad_buffer_size_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 1"):
        Sample(buffer_values=0)
