"""The figures of a bag of any length in bounded memory: a min/max envelope per pixel column.

`Envelopes` is a consumer of the join (tvsl_control.join): each series of the report's
figures (q, q_d, e, de, the windowed dde, u, s) is reduced, as its rows arrive, to the
minimum and the maximum of each of `columns` bins of equal time width -- one per pixel column
of the figure, so the line drawn through (bin, min), (bin, max), ... covers the pixels the
whole line would. A motion of at most 2 * `columns` samples is kept whole (the same figure as
the arrays give). Memory: `columns` x joints x 2 values per series, whatever the bag's length.
The time axis is known beforehand (the report's pass gives each motion's duration).
"""
from __future__ import annotations

import numpy as np

from .core.sim.metrics import ACCELERATION_WINDOW, MetricsAccumulator

#: Bins per figure: the axes of plots.plot_run are ~700 px wide at its 110 dpi.
COLUMNS = 1000
SERIES = ('q', 'q_d', 'e', 'de', 'dde', 'u', 's')


class _Series:
    def __init__(self, span: float, columns: int, raw: bool):
        self.w = span / columns if span > 0 else 1.0
        self.columns = columns
        self.raw = raw
        self.parts: list = []           # raw: (x, y) pieces
        self.lo = self.hi = None

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        if len(x) == 0:
            return
        if self.raw:
            self.parts.append((x, y))
            return
        if self.lo is None:
            self.lo = np.full((self.columns, y.shape[1]), np.nan)
            self.hi = np.full((self.columns, y.shape[1]), np.nan)
        b = np.clip((x / self.w).astype(np.int64), 0, self.columns - 1)
        at = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])   # x increases: bins are runs
        bins = b[at]
        self.lo[bins] = np.fmin(self.lo[bins], np.fmin.reduceat(y, at, axis=0))
        self.hi[bins] = np.fmax(self.hi[bins], np.fmax.reduceat(y, at, axis=0))

    def arrays(self):
        if self.raw:
            if not self.parts:
                return np.zeros(0), np.zeros((0, 1))
            return (np.concatenate([p[0] for p in self.parts]),
                    np.vstack([p[1] for p in self.parts]))
        if self.lo is None:
            return np.zeros(0), np.zeros((0, 1))
        keep = np.any(np.isfinite(self.lo) | np.isfinite(self.hi), axis=1)
        centre = (np.arange(self.columns) + 0.5) * self.w
        x = np.repeat(centre[keep], 2)
        y = np.empty((2 * int(keep.sum()), self.lo.shape[1]))
        y[0::2], y[1::2] = self.lo[keep], self.hi[keep]
        return x, y


class Envelopes:
    """Join consumer: the figures' series of the motions in `selected` (0-based indices),
    laid end to end on one time axis (each motion's t from its start, after the ones before).

    `durations` [s] and `samples` are each selected motion's, from the report's pass."""

    def __init__(self, selected, durations, samples, window: float = ACCELERATION_WINDOW,
                 columns: int = COLUMNS):
        self.selected = list(selected)
        self.offsets = dict(zip(self.selected, np.concatenate(([0.0],
                                                                np.cumsum(durations)[:-1]))))
        span = float(np.sum(durations))
        raw = int(np.sum(samples)) <= 2 * columns
        self.series = {k: _Series(span, columns, raw) for k in SERIES}
        self.window = window
        self.names = None
        self._on = False

    def start(self, m, names) -> None:
        self._on = m.index in self.offsets
        if not self._on:
            return
        self.names = tuple(names)
        self._m, self._off = m, self.offsets[m.index]
        self._acc = MetricsAccumulator(self.window, on_acceleration=self._dde)

    def _dde(self, ts, dde) -> None:
        self.series['dde'].add(ts + self._off, dde)

    def add(self, rows) -> None:
        if not self._on:
            return
        t = rows.stamp_ns * 1e-9 - self._m.start_ns * 1e-9
        e, de = rows.q - rows.q_d, rows.dq - rows.dq_d
        x = t + self._off
        for k, y in (('q', rows.q), ('q_d', rows.q_d), ('e', e), ('de', de), ('u', rows.u),
                     ('s', rows.s)):
            self.series[k].add(x, y)
        self._acc.add(t, e, de, rows.u)

    def end(self) -> None:
        if self._on:
            self._acc.result()   # the last window's accelerations
        self._on = False

    def arrays(self) -> dict:
        """{series: (x [s], y (m, n))} for plots.plot_series."""
        return {k: s.arrays() for k, s in self.series.items()}
