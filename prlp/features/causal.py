"""The causal (past-only) filter of the runtime view: a one-sided local linear fit.

A vehicle predicting at time ``g`` has only the observations at ``t ≤ g``. The paper's LOWESS
(:func:`prlp.features.pipeline.lowess_smooth`) is centred: its ±0.75 s window reaches about the
whole 5-frame prediction horizon into the future, so histories cut from it already contain the
future. The runtime view replaces it, for every model *input*, by the one-sided counterpart of
the same estimator:

* at each feature-rate time ``g`` a straight line is fitted by weighted least squares to the raw
  samples with ``g − window_s < t ≤ g`` (tricube weights in ``(g − t) / window_s``, the LOWESS
  kernel), and evaluated at ``g``. With one usable sample the estimate is that sample.
* ``vx_c, vy_c`` are the backward differences of these positions at the feature rate (eqs. 2–3,
  0 on a segment's first frame), ``ttc_c`` is eq. 4 of them: the same definitions as the paper
  view, applied to past-only positions.

Why a local linear fit and not the tracker's constant-velocity Kalman filter: the fit has one
parameter (its window, in seconds) and no noise model, so it needs no per-sensor tuning across
KITTI labels, VCI drone tracks and perceived bags (a Kalman filter's process / measurement noise
would have to be tuned to each source, i.e. to the data in front of us), it has no lag on
constant-velocity motion, and it is the same estimator family and kernel as the paper's LOWESS,
so the two views differ only by causality. It is cheap online: a few dozen weighted sums per
pedestrian and frame (see ``benchmarks/bench_online.py``).

Causality is exact: the value at ``g`` depends only on samples with ``t ≤ g`` (tested by changing
future raw samples and checking earlier rows are unchanged).
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from prlp.features.kinematics import relative_velocity, time_to_collision

CAUSAL_SUFFIX = "_c"
STATE = ("x", "y", "vx", "vy", "ttc")
CAUSAL_COLUMNS: tuple[str, ...] = tuple(c + CAUSAL_SUFFIX for c in STATE)
"""Runtime-view columns of the features table: ``x_c, y_c, vx_c, vy_c, ttc_c``."""

__all__ = [
    "CAUSAL_COLUMNS",
    "OnlineCausalFilter",
    "causal_positions",
    "causal_state",
    "local_linear",
    "with_causal_columns",
]


def causal_positions(
    t: np.ndarray, xy: np.ndarray, grid: np.ndarray, window_s: float
) -> np.ndarray:
    """One-sided local linear estimates of positions at ``grid`` from samples ``(t, xy)``.

    Args:
        t: Increasing sample times (s), shape ``(n,)``.
        xy: Samples, shape ``(n, c)`` (any number of channels).
        grid: Times to estimate at (s), each ``≥ t[0]``.
        window_s: Length of the past window (s), > 0.

    Returns:
        ``(len(grid), c)`` estimates; row ``i`` uses only samples with ``t ≤ grid[i]``.

    Raises:
        ValueError: Non-positive window or a grid time before the first sample.
    """
    if not window_s > 0:
        raise ValueError(f"window_s must be positive, got {window_s}")
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float).reshape(len(t), -1)
    grid = np.asarray(grid, dtype=float)
    if len(grid) == 0:
        return np.zeros((0, xy.shape[1]))
    if grid[0] < t[0] - 1e-9:
        raise ValueError("grid starts before the first sample: nothing to estimate from")
    last = np.searchsorted(t, grid + 1e-9, side="right") - 1  # newest sample ≤ g
    first = np.searchsorted(t, grid - window_s, side="right")  # oldest sample > g − window
    width = max(int(np.max(last - first + 1)), 1)
    idx = last[:, None] - np.arange(width)[None, :]  # newest first
    inside = idx >= np.maximum(first, 0)[:, None]
    idx = np.where(inside, idx, last[:, None])
    return local_linear(t[idx] - grid[:, None], xy[idx], inside, window_s)


def local_linear(
    d: np.ndarray, values: np.ndarray, inside: np.ndarray, window_s: float
) -> np.ndarray:
    """Tricube-weighted line through past samples, evaluated at ``d = 0`` (the estimate time).

    The kernel shared by the batch filter (:func:`causal_positions`) and the online one
    (:class:`OnlineCausalFilter`).

    Args:
        d: ``(n, m)`` sample time minus estimate time (≤ 0), newest sample in column 0.
        values: ``(n, m, c)`` sample values.
        inside: ``(n, m)`` which samples are in the window (column 0 always counts).
        window_s: Window length (s).

    Returns:
        ``(n, c)`` estimates; the newest sample where the line is undetermined.
    """
    u = np.minimum(np.maximum(-d / window_s, 0.0), 1.0)
    w = np.where(inside, (1.0 - u**3) ** 3, 0.0)
    w[:, 0] = np.maximum(w[:, 0], 1e-12)  # the newest sample always counts
    wd = w * d
    s0, s1, s2 = w.sum(1), wd.sum(1), (wd * d).sum(1)
    det = s0 * s2 - s1 * s1
    ok = det > 1e-9 * np.maximum(s0 * s2, 1e-300)
    t0 = np.einsum("nm,nmc->nc", w, values)
    t1 = np.einsum("nm,nmc->nc", wd, values)
    out = values[:, 0].copy()  # the newest sample where the line is undetermined
    np.divide(s2[:, None] * t0 - s1[:, None] * t1, det[:, None], out=out, where=ok[:, None])
    return out  # intercept at d = 0


class OnlineCausalFilter:
    """The same past-only filter, fed one raw sample at a time (what a vehicle runs).

    Keeps, per pedestrian id, the newest ``capacity`` raw samples in a ring buffer (all
    pedestrians in one array, so an estimate for every pedestrian is a few vectorised numpy
    operations over the samples inside the window only). Every sample is written twice, at its
    ring position and ``capacity`` further, so the newest samples of a pedestrian are always one
    contiguous run of flat indices (no modulo when gathering). :meth:`estimate` at time ``g``
    equals :func:`causal_positions` at ``g`` over the same samples (up to float rounding) as long
    as the window holds at most ``capacity`` samples (64: up to 64 Hz for a 1 s window).

    Args:
        window_s: Past window of the fit (s).
        capacity: Samples kept per pedestrian.
    """

    def __init__(self, window_s: float, capacity: int = 64) -> None:
        if not window_s > 0:
            raise ValueError(f"window_s must be positive, got {window_s}")
        self.window_s = float(window_s)
        self.capacity = int(capacity)
        self._slot: dict[str, int] = {}
        self._free: list[int] = []
        self._t = np.zeros(0)  # (slot · 2 capacity + ring position): sample times
        self._xy = np.zeros((0, 2))  # the same rows: sample positions
        # per-slot ring head and sample count as Python ints: updates are scalar work
        self._count: list[int] = []
        self._head: list[int] = []

    def update(self, ped: str, t: float, x: float, y: float) -> None:
        """Add a raw observation of ``ped`` (times must increase per pedestrian)."""
        slot = self._slot.get(ped)
        if slot is None:
            slot = self._free.pop() if self._free else self._grow()
            self._slot[ped] = slot
            self._count[slot], self._head[slot] = 0, -1
        head = (self._head[slot] + 1) % self.capacity
        at = 2 * self.capacity * slot + head
        self._t[at] = self._t[at + self.capacity] = t
        self._xy[at] = self._xy[at + self.capacity] = (x, y)
        self._head[slot] = head
        if self._count[slot] < self.capacity:
            self._count[slot] += 1

    def _grow(self) -> int:
        n = len(self._count)
        extra = max(n, 8)
        rows = 2 * self.capacity * extra
        self._t = np.concatenate([self._t, np.zeros(rows)])
        self._xy = np.concatenate([self._xy, np.zeros((rows, 2))])
        self._count.extend([0] * extra)
        self._head.extend([-1] * extra)
        self._free.extend(range(n + extra - 1, n, -1))
        return n

    def forget(self, ped: str) -> None:
        """Drop a pedestrian (its track ended or was cut at a gap)."""
        slot = self._slot.pop(ped, None)
        if slot is not None:
            self._free.append(slot)

    def estimate(self, peds: list[str], g: float) -> np.ndarray:
        """``(len(peds), 2)`` filtered positions at ``g`` (≥ every sample fed so far).

        Raises:
            KeyError: A pedestrian was never updated.
        """
        slots = [self._slot[p] for p in peds]
        if not slots:
            return np.zeros((0, 2))
        cap = self.capacity
        counts = np.array([self._count[s] for s in slots], dtype=np.int64)
        newest = np.array([2 * cap * s + cap + self._head[s] for s in slots], dtype=np.int64)
        age = np.arange(max(int(counts.max()), 1))
        rows = newest[:, None] - age[None, :]  # newest first, contiguous per pedestrian
        d = self._t.take(rows) - g
        # times fall with age, so the in-window samples are a prefix of each row: keep only
        # the widest prefix (zero-weight samples add nothing to the fit)
        inside = (age[None, :] < counts[:, None]) & (d > -self.window_s)
        inside[:, 0] = True
        width = int(inside.sum(axis=1).max())
        values = self._xy.take(rows[:, :width], axis=0)
        return local_linear(d[:, :width], values, inside[:, :width], self.window_s)


def causal_state(xy: np.ndarray, fps: float, ttc_cap_s: float) -> np.ndarray:
    """``x, y, vx, vy, ttc`` of past-only positions at the feature rate, ``(n, 5)``.

    Velocity is the backward difference (0 on the first row), TTC eq. 4 — both past-only.
    """
    v = relative_velocity(xy, 1.0 / fps)
    ttc = time_to_collision(xy[:, 0], xy[:, 1], v[:, 0], v[:, 1], ttc_cap_s)
    return np.column_stack([xy, v, ttc])


def with_causal_columns(
    table: pd.DataFrame, window_s: float, ttc_cap_s: float, fps: float | None = None
) -> pd.DataFrame:
    """Add ``x_c, y_c, vx_c, vy_c, ttc_c`` to a table whose ``x, y`` are *raw* positions.

    For tables that did not come from :func:`prlp.features.compute_features` (which computes
    the causal columns from the raw tracks itself): each gap-free segment (see
    :func:`prlp.history.segments`) is filtered in time order, with its rows' ``x, y`` as the
    samples and the rows' times as the grid. Never apply it to LOWESS-smoothed positions: they
    already hold the future.

    Args:
        table: ``track_id, t, x, y`` rows at one frame rate.
        window_s: Past window of the fit (s); ``features.causal_window_s``.
        ttc_cap_s: TTC cap (s).
        fps: Frame rate; inferred when None.

    Returns:
        A copy of ``table`` (same row order) with the causal columns set.
    """
    from prlp.history import infer_fps, segments

    fps = fps or infer_fps(table)
    df, seg = segments(table.assign(_row=np.arange(len(table))), fps)
    out = np.empty((len(df), len(CAUSAL_COLUMNS)))
    t = df["t"].to_numpy(dtype=float)
    xy = df[["x", "y"]].to_numpy(dtype=float)
    bounds = np.r_[0, np.flatnonzero(np.diff(seg)) + 1, len(df)]
    for a, b in itertools.pairwise(bounds):
        pos = causal_positions(t[a:b], xy[a:b], t[a:b], window_s)
        out[a:b] = causal_state(pos, fps, ttc_cap_s)
    result = table.copy()
    order = df["_row"].to_numpy()
    for j, name in enumerate(CAUSAL_COLUMNS):
        column = np.empty(len(df))
        column[order] = out[:, j]
        result[name] = column
    return result
