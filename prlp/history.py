"""The one history builder: which observed states get a prediction, and from which rows.

Trajectory training windows, the ADE study, the end-to-end evaluation, :class:`RiskPredictor`
and both served pyfunc models build their model inputs here, so a state is predicted from the
same rows in training, evaluation and serving.

Rules (all in :func:`build_histories`):

* **Segments**: rows are sorted by ``track_id, t`` and a segment ends where the track changes or
  two consecutive rows are more than ``1.5`` frame intervals apart (:func:`segments`); histories
  and futures never cross a segment boundary.
* **Origins**: every row with at least ``min_obs`` rows of its segment up to and including it is
  an observed state that gets a prediction (paper: from the 4th frame on).
* **History**: the most recent ``max_obs`` rows of the segment up to the origin.
* **View**: ``"runtime"`` (what the gate trusts) reads the model inputs and the current state
  from the causal columns ``x_c, y_c, vx_c, vy_c, ttc_c`` (past-only filter,
  :mod:`prlp.features.causal`); ``"paper"`` reads the whole-track LOWESS columns
  ``x, y, vx, vy, ttc``. Other input columns (``ego_speed``, ``ego_yaw_rate``) are the same in
  both views. Model input column names stay canonical (``x, y, ...``): the view only decides
  which table columns fill them. The truth (future positions :meth:`Histories.future`, true
  levels) always comes from the whole-track columns.

Example::

    h = build_histories(features, ("x", "y"), min_obs=4, max_obs=12, view="runtime")
    xy = model.predict(h.histories())        # (n, t_pred, 2)
    target = h.targets(t_pred)               # rows of the true future states, -1 past the end
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd

from prlp.errors import InputError, SchemaError

View = Literal["runtime", "paper"]
VIEWS: tuple[str, ...] = ("runtime", "paper")
GAP_FRAMES = 1.5
"""A segment ends where consecutive rows are more than this many frame intervals apart."""

_CAUSAL = {"x": "x_c", "y": "y_c", "vx": "vx_c", "vy": "vy_c", "ttc": "ttc_c"}
STATE = ("x", "y", "vx", "vy", "ttc")

__all__ = [
    "GAP_FRAMES",
    "STATE",
    "VIEWS",
    "Histories",
    "build_histories",
    "infer_fps",
    "segments",
    "view_columns",
]


def view_columns(columns: Sequence[str], view: str) -> tuple[str, ...]:
    """Table columns that fill the model columns ``columns`` in ``view``.

    ``view_columns(("x", "y", "ego_speed"), "runtime") == ("x_c", "y_c", "ego_speed")``.

    Raises:
        InputError: Unknown view.
    """
    if view not in VIEWS:
        raise InputError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    if view == "paper":
        return tuple(columns)
    return tuple(_CAUSAL.get(c, c) for c in columns)


def _refuse_missing_inputs(df: pd.DataFrame, names: Sequence[str], values: np.ndarray) -> None:
    """Refuse a NaN in a model input other than ego motion (``ego_*``, read as at rest).

    A missing position or velocity would otherwise enter the model as 0 (the rear axle): a
    wild state, served without a word.

    Raises:
        InputError: Names the column and the first track and time with the missing value.
    """
    for j, name in enumerate(names):
        if name.startswith("ego_"):
            continue
        bad = np.flatnonzero(np.isnan(values[:, j]))
        if len(bad):
            row = df.iloc[int(bad[0])]
            raise InputError(
                f"model input {name!r} is missing (NaN) in {len(bad)} row(s), first at track "
                f"{row['track_id']!r} t={float(row['t']):.3f} s"
            )


def infer_fps(table: pd.DataFrame) -> float:
    """Frame rate of a features table: the inverse median time step within tracks (Hz).

    Raises:
        InputError: No track has two rows with different times.
    """
    df = table.sort_values(["track_id", "t"], kind="stable")
    ids = df["track_id"].to_numpy()
    dt = np.diff(df["t"].to_numpy(dtype=np.float64))[ids[1:] == ids[:-1]]
    dt = dt[dt > 0]
    if len(dt) == 0:
        raise InputError("features table has no track with two or more frames")
    return float(np.round(1.0 / np.median(dt), 6))


def segments(table: pd.DataFrame, fps: float) -> tuple[pd.DataFrame, np.ndarray]:
    """Sort by ``track_id, t`` and number the gap-free segments.

    Args:
        table: Rows with ``track_id`` and ``t``.
        fps: Frame rate (Hz); a step over ``GAP_FRAMES / fps`` starts a new segment.

    Returns:
        The sorted table (fresh ``RangeIndex``) and the segment number of each of its rows
        (0, 1, ... in order).
    """
    df = table.sort_values(["track_id", "t"], kind="stable").reset_index(drop=True)
    ids = df["track_id"].to_numpy()
    t = df["t"].to_numpy(dtype=float)
    new = np.r_[True, (ids[1:] != ids[:-1]) | (np.diff(t) > GAP_FRAMES / fps)]
    return df, np.cumsum(new) - 1


@dataclass(frozen=True)
class Histories:
    """The observed states of a table and their histories (see the module docstring).

    Attributes:
        table: The input sorted by ``track_id, t`` (row numbers below refer to it).
        values: ``(len(table), c)`` model inputs of every row in the chosen view (nulls → 0).
        columns: The model input columns (canonical names).
        view: ``"runtime"`` or ``"paper"``.
        fps: Frame rate (Hz).
        origin: ``(n,)`` row of each observed state.
        first: ``(n,)`` first history row of each observed state.
        seg_end: ``(n,)`` end (exclusive) of the origin's segment.
        max_obs: Longest history.
    """

    table: pd.DataFrame
    values: np.ndarray
    columns: tuple[str, ...]
    view: str
    fps: float
    origin: np.ndarray
    first: np.ndarray
    seg_end: np.ndarray
    max_obs: int

    def __len__(self) -> int:
        return len(self.origin)

    @property
    def lengths(self) -> np.ndarray:
        """``(n,)`` number of history rows of each observed state."""
        return self.origin - self.first + 1

    def histories(self) -> list[np.ndarray]:
        """Unpadded ``(t_i, c)`` histories, oldest row first (the predictor input)."""
        return [self.values[a : b + 1] for a, b in zip(self.first, self.origin, strict=True)]

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """``(n, max_obs, c)`` histories right-aligned (padding repeats the oldest row), lengths."""
        offsets = np.arange(-self.max_obs + 1, 1)
        rows = np.maximum(self.origin[:, None] + offsets[None, :], self.first[:, None])
        return self.values[rows], self.lengths

    def targets(self, t_pred: int) -> np.ndarray:
        """``(n, t_pred)`` rows ``1..t_pred`` frames after each origin; -1 past its segment."""
        target = self.origin[:, None] + np.arange(1, t_pred + 1)[None, :]
        return np.where(target < self.seg_end[:, None], target, -1)

    def complete(self, t_pred: int) -> Histories:
        """Only the observed states whose next ``t_pred`` frames are all in their segment."""
        return self.take(np.flatnonzero(self.origin + t_pred < self.seg_end))

    def future(self, t_pred: int) -> np.ndarray:
        """``(n, t_pred, 2)`` true future ``x, y`` (whole-track columns); NaN past the segment."""
        xy = self.table[["x", "y"]].to_numpy(dtype=float)
        target = self.targets(t_pred)
        out = xy[np.maximum(target, 0)]
        out[target < 0] = np.nan
        return out

    def state(self, columns: Sequence[str] = STATE) -> np.ndarray:
        """``(n, len(columns))`` current state at each origin, in this view's columns."""
        names = list(view_columns(columns, self.view))
        _require(self.table, names)
        return self.table[names].to_numpy(dtype=float)[self.origin]

    def last_position(self) -> np.ndarray:
        """``(n, 2)`` last observed ``x, y`` in this view (the start of a predicted path)."""
        return self.state(("x", "y"))

    def take(self, index: np.ndarray) -> Histories:
        """The observed states at ``index`` (integer positions into ``origin``)."""
        return Histories(
            self.table, self.values, self.columns, self.view, self.fps,
            self.origin[index], self.first[index], self.seg_end[index], self.max_obs,
        )  # fmt: skip


def _require(table: pd.DataFrame, names: Sequence[str]) -> None:
    missing = [c for c in names if c not in table.columns]
    if missing:
        hint = ""
        if any(c.endswith("_c") for c in missing):
            hint = " (runtime-view columns: recompute the features with `prlp features`)"
        raise SchemaError(f"features table lacks column(s) {', '.join(missing)}{hint}")


def build_histories(
    table: pd.DataFrame,
    columns: Sequence[str],
    *,
    min_obs: int,
    max_obs: int,
    view: str = "runtime",
    fps: float | None = None,
) -> Histories:
    """Every observed state with at least ``min_obs`` rows of history, and its history.

    Args:
        table: Features table (``track_id, t``, the view's columns for ``columns``; ``x, y``
            for the truth).
        columns: Model input columns, canonical names (``x, y`` first).
        min_obs: Rows observed before the first prediction of a segment (>= 2).
        max_obs: Most recent rows kept as history (>= min_obs).
        view: ``runtime`` (causal inputs) or ``paper`` (whole-track LOWESS inputs).
        fps: Frame rate; inferred from the table when None.

    Returns:
        The :class:`Histories`, origins in track then time order.

    Raises:
        SchemaError: A needed column is missing.
        InputError: Bad ``min_obs``/``max_obs``/view, or no track with two frames (fps).
    """
    if not 2 <= min_obs <= max_obs:
        raise InputError(f"need 2 <= min_obs <= max_obs, got min_obs={min_obs}, max_obs={max_obs}")
    names = view_columns(columns, view)
    _require(table, ["track_id", "t", *names])
    fps = float(fps or infer_fps(table))
    df, seg = segments(table, fps)
    values = df[list(names)].to_numpy(dtype=float, na_value=np.nan)
    _refuse_missing_inputs(df, names, values)
    values = np.where(np.isnan(values), 0.0, values)  # ego motion not recorded: at rest
    starts = np.r_[0, np.flatnonzero(np.diff(seg)) + 1] if len(df) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], len(df)]
    seg_start = starts[seg]
    origin = np.flatnonzero(np.arange(len(df)) - seg_start >= min_obs - 1)
    first = np.maximum(origin - max_obs + 1, seg_start[origin])
    return Histories(
        df, values, tuple(columns), view, fps,
        origin, first, ends[seg[origin]], int(max_obs),
    )  # fmt: skip
