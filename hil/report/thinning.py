"""Which plant periods a report keeps: bounded memory, every peak kept, at any run length.

A run keeps every period, exactly as recorded, up to :data:`FULL_RESOLUTION_ROWS`
(10 simulated minutes). Past that, the kept rows are cut into buckets of
consecutive periods, and of each bucket only the periods that hold some
column's minimum or maximum in it (and the bucket's first and last) are kept,
so a min/max-decimated line (what the plots draw) and every extreme (the peak
winding temperature, the largest excess over the derating envelope, the lowest
SOC) come out as with every period; the rows in the windows around marked
instants (the first cutoff crossings, drawn at full resolution) are all kept.

The bucket adapts to the run as it goes, not to the length a scenario planned
(a long scenario stopped early keeps its detail): the first bucket is
``FULL_RESOLUTION_ROWS / TARGET_BUCKETS`` periods, and whenever the run spans more
than :data:`TARGET_BUCKETS` buckets the bucket doubles and the rows kept so far
are thinned again at the new size (a bucket of the new size is two of the old,
so its extremes are among the rows already kept: nothing is lost twice). A
long run then spans 750 to 1500 buckets, at most two rows per tracked column
and bucket plus two: about 25 000 to 45 000 rows (3 to 5 MB) for any length.
"""

from __future__ import annotations

from array import array
from collections import deque
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FULL_RESOLUTION_ROWS = 60_000  # 10 min of 10 ms periods: every row kept
TARGET_BUCKETS = 1_500  # beyond: this many buckets over the run (as many as a plot draws)

Row = tuple[float, ...]


class RowThinner:
    """Keeps the rows of a run as the module docstring says.

    Columns ``tracked`` (indices into a row) are the ones whose extremes are kept.
    ``window_before``/``window_after``: rows kept around each of the first
    ``max_windows`` marked rows. ``full_rows``: rows kept whole before thinning
    starts (None: keep every row, for comparisons).
    """

    def __init__(self, tracked: Sequence[int], *, window_before: int, window_after: int,
                 max_windows: int, full_rows: int | None = FULL_RESOLUTION_ROWS) -> None:
        self._full_rows = full_rows
        self.bucket = 1  # rows per bucket; 1 until full_rows have been seen
        self._tracked = tuple(tracked)
        self._buffer: list[tuple[int, Row]] = []
        # the kept rows, flat: 8 bytes a value (row index, pinned flag, then its values)
        self._index = array("q")
        self._pinned = array("b")
        self._values = array("d")
        self._width = 0
        self._recent: deque[tuple[int, Row]] = deque(maxlen=max(1, window_before))
        self._window_after = window_after
        self._windows_left = max_windows
        self._capture_until = -1
        self.rows_seen = 0

    def add(self, row: Row, mark: bool = False) -> None:
        i = self.rows_seen
        self.rows_seen += 1
        self._width = len(row)
        self._recent.append((i, row))
        if mark and self._windows_left > 0:
            self._windows_left -= 1
            for j, r in self._recent:
                if j != i:
                    self._keep(j, r, pinned=True)
            self._capture_until = i + self._window_after
            self._keep(i, row, pinned=True)
            return
        if i <= self._capture_until:
            self._keep(i, row, pinned=True)
            return
        if self.bucket == 1:
            self._keep(i, row)
            if self._full_rows is not None and self.rows_seen >= self._full_rows:
                self._coarsen(max(2, self._full_rows // TARGET_BUCKETS))
            return
        if self._buffer and self._buffer[0][0] // self.bucket != i // self.bucket:
            self._close_bucket()  # the bucket ended on a row kept whole (a window)
        self._buffer.append((i, row))
        if (i + 1) % self.bucket == 0:  # buckets are aligned at row 0, so they nest
            self._close_bucket()
            if self.rows_seen > TARGET_BUCKETS * self.bucket:
                self._coarsen(2 * self.bucket)

    def _extremes(self, values: Sequence[Row]) -> set[int]:
        """Positions in ``values`` of the first, the last and each tracked column's min/max."""
        keep = {0, len(values) - 1}
        for c in self._tracked:
            lo = hi = 0
            lo_v = hi_v = values[0][c]
            for k in range(1, len(values)):
                v = values[k][c]
                if v < lo_v or (lo_v != lo_v and v == v):  # NaN never wins
                    lo, lo_v = k, v
                if v > hi_v or (hi_v != hi_v and v == v):
                    hi, hi_v = k, v
            keep.add(lo)
            keep.add(hi)
        return keep

    def _close_bucket(self) -> None:
        buf = self._buffer
        if not buf:
            return
        for k in sorted(self._extremes([r for _, r in buf])):
            self._keep(*buf[k])
        self._buffer = []

    def _coarsen(self, bucket: int) -> None:
        """Thin the rows kept so far to buckets of ``bucket`` rows (aligned at row 0)."""
        self._close_bucket()
        self.bucket = bucket
        if not self._index:
            return
        w = self._width
        index = np.frombuffer(self._index, dtype=np.int64).copy()
        pinned = np.frombuffer(self._pinned, dtype=np.int8).copy()
        values = np.frombuffer(self._values, dtype=np.float64).reshape(-1, w).copy()
        order = np.argsort(index, kind="stable")
        index, pinned, values = index[order], pinned[order], values[order]
        self._index, self._pinned, self._values = array("q"), array("b"), array("d")
        groups = index // bucket
        starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
        ends = np.r_[starts[1:], index.size]
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            rows = [tuple(r) for r in values[a:b].tolist()]
            keep = self._extremes(rows) | {k for k in range(b - a) if pinned[a + k]}
            for k in sorted(keep):
                self._index.append(int(index[a + k]))
                self._pinned.append(int(pinned[a + k]))
                self._values.extend(rows[k])

    def _keep(self, i: int, row: Row, pinned: bool = False) -> None:
        self._index.append(i)
        self._pinned.append(1 if pinned else 0)
        self._values.extend(row)

    def rows(self, width: int) -> npt.NDArray[np.float64]:
        """The kept rows in order, once each, as a ``(rows, width)`` array (closes the
        bucket in progress)."""
        self._close_bucket()
        if not self._index:
            return np.zeros((0, width), dtype=np.float64)
        table = np.frombuffer(self._values, dtype=np.float64).reshape(-1, self._width)
        _, first = np.unique(np.frombuffer(self._index, dtype=np.int64), return_index=True)
        return table[first]
