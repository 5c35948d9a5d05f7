"""A gate's sample of floats for exact percentiles, in memory that does not grow with the run.

``command_timing`` takes the p50/p99/max of every command period and response
latency, ``derating`` the medians of the motor current before and after its
engage: one value per command or per period, 8 bytes each, about 11 MB per
hour of run when held in memory. :class:`Sample` holds the newest
``buffer_values`` in memory and spills the rest, 8 bytes a value, to an
anonymous temporary file (unlinked at once: nothing is left behind, even by
a SIGKILL).

Its percentiles are **exactly numpy's** (``np.percentile``, linear method),
bit for bit, so streaming changes no figure: a sample that never spilled is
handed to numpy itself; a spilled one finds the order statistics numpy would
interpolate between by narrowing histogram passes over the file (each pass
keeps the one bin holding the wanted rank, until a bin holds one value or few
enough to sort), then interpolates them with numpy's own formula
(``numpy.lib._function_base_impl._lerp``). ``tests/test_gate_sample.py``
checks the two against each other on random, duplicated and skewed data.
A pass reads the file in chunks of 128 kB; a few passes per rank, about 1 MB of
temporaries at most.
"""

from __future__ import annotations

import math
import tempfile
from array import array
from collections.abc import Iterator, Sequence
from typing import IO

import numpy as np
import numpy.typing as npt

BUFFER_VALUES = 65_536  # 512 kB in memory; a 10 min run's 60 000 periods never spill
SORT_VALUES = 4_096  # a narrowed range this small is sorted
READ_VALUES = 16_384  # values a pass reads at a time (128 kB)
BINS = 4_096  # per narrowing pass
SPILL_VALUES = 8_192  # values written to the file at a time
_F64 = np.dtype(np.float64)


class Sample:
    """Floats appended one at a time; exact percentiles at the end (see the module doc)."""

    __slots__ = ("_buf", "_cap", "_file", "_max", "_min", "_nans", "_sort", "_spilled")

    def __init__(self, buffer_values: int = BUFFER_VALUES, sort_values: int = SORT_VALUES
                 ) -> None:
        if buffer_values < 1 or sort_values < 1:
            raise ValueError("buffer_values and sort_values must be at least 1")
        self._cap = buffer_values
        self._sort = sort_values
        self._buf = array("d")
        self._file: IO[bytes] | None = None
        self._spilled = 0
        self._min = math.inf
        self._max = -math.inf
        self._nans = 0

    def __len__(self) -> int:
        return self._spilled + len(self._buf)

    def __bool__(self) -> bool:
        return len(self) > 0

    def append(self, value: float) -> None:
        self._buf.append(value)
        if len(self._buf) >= self._cap:
            self._spill()

    def _spill(self) -> None:
        if self._file is None:
            # lives as long as the sample (closed by close() or when collected)
            self._file = tempfile.TemporaryFile(prefix="hil-sample-")  # noqa: SIM115
        # a slice at a time (64 kB: tens of microseconds, in the live bench's period path),
        # not the whole buffer
        n = min(len(self._buf), SPILL_VALUES)
        self._nans, self._min, self._max = _merged(
            (self._nans, self._min, self._max), np.frombuffer(self._buf, dtype=_F64)[:n])
        self._file.seek(0, 2)
        self._buf[:n].tofile(self._file)
        self._spilled += n
        del self._buf[:n]

    def _totals(self) -> tuple[int, float, float]:
        """(NaNs, min, max) of every value: the spilled ones' and the buffer's."""
        return _merged((self._nans, self._min, self._max),
                       np.frombuffer(self._buf, dtype=_F64))

    def min(self) -> float | None:
        """The smallest value (what Python's ``min`` of the values gives), None when empty."""
        if not self:
            return None
        if self._file is None:
            return min(self._buf)
        nans, lo, _ = self._totals()
        if nans:  # Python's min over NaNs depends on their order: take it in that order
            return min(v for chunk in self._chunks() for v in chunk.tolist())
        return lo

    def close(self) -> None:
        """Drop the spill file (also done when the sample is collected)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    # ----------------------------------------------------------------- reading
    def _chunks(self) -> Iterator[npt.NDArray[np.float64]]:
        """Every value, in chunks (the file's first, in order, then the buffer)."""
        if self._file is not None:
            self._file.seek(0)
            left = self._spilled
            while left:
                chunk = np.fromfile(self._file, dtype=_F64, count=min(left, READ_VALUES))
                if chunk.size == 0:
                    raise OSError("the sample's spill file is shorter than written")
                left -= chunk.size
                yield chunk
        values = np.frombuffer(self._buf, dtype=_F64)
        for i in range(0, values.size, READ_VALUES):  # the buffer in slices too (views)
            yield values[i:i + READ_VALUES]

    def percentiles(self, qs: Sequence[float]) -> list[float | None]:
        """``np.percentile(values, qs)`` (linear), None for each when there is no value."""
        n = len(self)
        if n == 0:
            return [None for _ in qs]
        if self._file is None:
            return [float(v) for v in np.percentile(np.frombuffer(self._buf, dtype=_F64),
                                                    list(qs))]
        nans, lo, hi = self._totals()
        if nans:  # numpy's answer for a sample holding NaN
            return [math.nan for _ in qs]
        if not (math.isfinite(lo) and math.isfinite(hi)):
            whole = np.concatenate(list(self._chunks()))  # infinities: numpy on the lot
            return [float(v) for v in np.percentile(whole, list(qs))]
        # numpy's linear method: virtual index (n - 1) * q, its floor and the next rank,
        # both clipped to the last, gamma = virtual index - floor (numpy's _get_indexes)
        quantiles = np.true_divide(np.asarray(qs, dtype=np.float64), 100)
        virtual = (n - 1) * quantiles
        out: list[float | None] = []
        cache: dict[int, float] = {}
        for v in virtual.tolist():
            if v >= n - 1:
                prev = nxt = n - 1
                gamma = v + 1.0  # numpy's previous index is -1 there
            else:
                prev = max(0, math.floor(v))
                nxt = prev + 1
                gamma = v - prev
            for rank in (prev, nxt):
                if rank not in cache:
                    cache[rank] = self._order_statistic(rank, lo, hi)
            a, b = cache[prev], cache[nxt]
            out.append(_lerp(a, b, gamma))
        return out

    def _order_statistic(self, rank: int, lo: float, hi: float) -> float:
        """The value of 0-based ``rank`` in ascending order, exactly (all within [lo, hi]).

        The narrowing works on order-preserving unsigned keys of the floats' bits
        (:func:`_keys`), so a bin is a contiguous range of representable values: exact at
        any magnitude or spread (no scale to overflow). -0.0 sorts just below +0.0 there,
        where numpy holds them equal: a zero percentile may differ from numpy's in sign.
        """
        lo_k, hi_k = int(_keys(np.array([lo]))[0]), int(_keys(np.array([hi]))[0])
        below = 0  # values with a key below lo_k
        while True:
            if lo_k == hi_k:
                return float(_floats(np.array([lo_k], dtype=np.uint64))[0])
            lo_u, hi_u = np.uint64(lo_k), np.uint64(hi_k)
            inside = 0
            for chunk in self._chunks():
                k = _keys(chunk)
                inside += int(np.count_nonzero((k >= lo_u) & (k <= hi_u)))
            if inside <= self._sort:  # few enough: sort them
                kept = []
                for chunk in self._chunks():
                    k = _keys(chunk)
                    kept.append(k[(k >= lo_u) & (k <= hi_u)])
                key = np.sort(np.concatenate(kept))[rank - below]
                return float(_floats(np.array([key], dtype=np.uint64))[0])
            # one histogram pass: bin = (key - lo) >> shift, at most BINS bins over the span
            shift = np.uint64(max(0, (hi_k - lo_k).bit_length() - BINS.bit_length() + 1))
            counts = np.zeros(BINS, dtype=np.int64)
            bin_min = np.full(BINS, np.iinfo(np.uint64).max, dtype=np.uint64)
            bin_max = np.zeros(BINS, dtype=np.uint64)
            for chunk in self._chunks():
                k = _keys(chunk)
                k = k[(k >= lo_u) & (k <= hi_u)]
                b = ((k - lo_u) >> shift).astype(np.intp)
                counts += np.bincount(b, minlength=BINS)
                np.minimum.at(bin_min, b, k)
                np.maximum.at(bin_max, b, k)
            cumulative = np.cumsum(counts)
            j = int(np.searchsorted(cumulative, rank - below, side="right"))
            below += int(cumulative[j - 1]) if j else 0
            lo_k, hi_k = int(bin_min[j]), int(bin_max[j])


_SIGN = np.uint64(1 << 63)


def _keys(values: npt.NDArray[np.float64]) -> npt.NDArray[np.uint64]:
    """Unsigned keys that sort as the floats do (NaN excluded): flip the sign bit of a
    positive float, every bit of a negative one."""
    u = np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)
    return np.where(u & _SIGN, ~u, u | _SIGN)


def _floats(keys: npt.NDArray[np.uint64]) -> npt.NDArray[np.float64]:
    """The floats of :func:`_keys`."""
    u = np.where(keys & _SIGN, keys ^ _SIGN, ~keys)
    return u.view(np.float64)


def _merged(stats: tuple[int, float, float], values: npt.NDArray[np.float64]
            ) -> tuple[int, float, float]:
    """(NaNs, min, max) of ``stats``' values and ``values`` together."""
    nans, lo, hi = stats
    if not values.size:
        return stats
    n = int(np.count_nonzero(np.isnan(values)))
    if n < values.size:
        lo, hi = min(lo, float(np.nanmin(values))), max(hi, float(np.nanmax(values)))
    return nans + n, lo, hi


def _lerp(a: float, b: float, t: float) -> float:
    """numpy's ``_lerp`` on float64 scalars: a + (b - a) t, from b's side when t >= 0.5."""
    a64, b64, t64 = np.float64(a), np.float64(b), np.float64(t)
    diff = b64 - a64
    if t64 >= 0.5:
        return float(b64 - diff * (1 - t64))
    return float(a64 + diff * t64)

