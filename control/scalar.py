"""The array namespace of :mod:`control.law` for single values, at Python's speed.

The reference controller runs the law on one value at a time, 100 times a
second, on the critical path of every LOCKSTEP round trip. With ``numpy`` as the
namespace a step costs 48 to 53 us, nearly all of it in ``np.clip``, ``np.where``
and ``np.maximum`` called on scalars (a ufunc call is a microsecond or more);
this module gives the same answers with plain comparisons (9 to 11 us a step,
measured with timeit on the 2-vCPU EPYC VM, 2026-12-22).

Every function returns exactly what its NumPy namesake returns for float64
scalars, bit for bit: NaN propagates as in NumPy, and where two zeros of
opposite sign compare equal the same one is returned (``tests/test_law_scalar.py``
checks it against NumPy over fuzzed and edge values, signed zeros, infinities
and NaN among them). Comparisons of the law's inputs must give NumPy booleans
(the law negates them with ``~``, which on a Python ``bool`` gives -1 or -2): the
caller passes the law's inputs as ``numpy.float64`` (:func:`f64`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

f64 = np.float64


def asarray(x: Any) -> Any:
    """A float64 scalar (what ``np.asarray(0.0)`` holds, without the array)."""
    return np.float64(x)


def ones_like(x: Any) -> Any:
    return np.float64(1.0)


def where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def maximum(a: Any, b: Any) -> Any:
    """``np.maximum``: NaN if either is NaN, else the larger (``b`` when equal)."""
    return a if (a > b or a != a) else b


def minimum(a: Any, b: Any) -> Any:
    """``np.minimum``: NaN if either is NaN, else the smaller (``b`` when equal)."""
    return a if (a < b or a != a) else b


def clip(x: Any, lo: Any, hi: Any) -> Any:
    """``np.clip(x, lo, hi)`` for scalars: NaN anywhere gives NaN, and unlike
    ``np.maximum`` and ``np.minimum`` a bound equal to ``x`` gives ``x`` back
    (``np.clip(-0.0, 0.0, 1.0)`` is ``-0.0``)."""
    if x != x:
        return x
    if lo != lo or x < lo:
        x = lo
    if x != x or hi != hi or x > hi:
        return hi if x == x else x
    return x
