"""Observation/prediction windows over feature tracks, and track-grouped cross-validation folds.

For every track and every time index ``t`` (0-based) from ``min_obs - 1`` to ``len - 1 - t_pred``,
a window observes frames ``..t`` (the most recent ``max_obs`` of them; shorter histories are
padded and carry their length) and predicts the ``t_pred`` positions ``t+1..t+t_pred``
(paper section 3.2: "t begins at the 4th frame and ends at the penultimate T_pred-th frame").
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from prlp.errors import InputError, SchemaError

POSITION = ("x", "y")
EXTRA_INPUTS = ("ego_speed", "ego_yaw_rate")


def input_columns(extra_inputs: bool) -> tuple[str, ...]:
    """Feature-table columns each history row carries: ``x, y`` (+ ego speed / yaw rate)."""
    return POSITION + EXTRA_INPUTS if extra_inputs else POSITION


@dataclass(frozen=True)
class Windows:
    """A batch of prediction windows.

    Attributes:
        history: ``(n, max_obs, c)`` observed rows, oldest first, valid rows at the *end*
            (``history[i, -lengths[i]:]``); padding rows repeat the oldest valid row.
        lengths: ``(n,)`` number of valid history rows (``min_obs..max_obs``).
        future: ``(n, t_pred, 2)`` true future ``x, y``.
        groups: ``(n,)`` track id of each window (the cross-validation group).
    """

    history: np.ndarray
    lengths: np.ndarray
    future: np.ndarray
    groups: np.ndarray

    def __len__(self) -> int:
        return len(self.lengths)

    def take(self, index: np.ndarray) -> Windows:
        """The windows at ``index`` (integer positions)."""
        return Windows(
            self.history[index], self.lengths[index], self.future[index], self.groups[index]
        )

    def horizon(self, t_pred: int) -> Windows:
        """The same windows with the future cut to the first ``t_pred`` steps."""
        return Windows(self.history, self.lengths, self.future[:, :t_pred], self.groups)

    def histories(self) -> list[np.ndarray]:
        """The histories as a list of unpadded ``(t_i, c)`` arrays (the predictor input)."""
        return [h[-n:] for h, n in zip(self.history, self.lengths, strict=True)]


def track_arrays(
    features: pd.DataFrame,
    columns: Sequence[str],
    fps: float | None = None,
    group_by: str = "track",
) -> tuple[list[str], list[np.ndarray]]:
    """Split a features table into per-track arrays of ``columns``, ordered by time.

    A track is cut where two consecutive rows are more than 1.5 frame intervals apart, so every
    segment is evenly sampled. Null ego speed / yaw rate become 0. The group of a segment is its
    pedestrian: the track id without a ``#k`` split suffix (the features stage names the pieces of
    a track split at a gap ``<id>#1``, ``<id>#2``...), so the pieces never straddle folds.

    Args:
        features: Features table (``prlp.schema.FEATURES``).
        columns: Columns to extract, in order.
        fps: Frame rate; inferred from the table when None.
        group_by: ``track`` (the pedestrian's track) or ``clip``: the recording, i.e. the scene
            without a trailing ``/veh<id>`` (VCI scenes are ``<clip>/veh<id>``, one per ego
            vehicle, so one pedestrian seen by several ego vehicles stays in one group).

    Returns:
        Segment group ids (the pedestrian's track id) and the ``(len, len(columns))`` float arrays.

    Raises:
        SchemaError: A needed column is missing.
    """
    missing = [c for c in ("track_id", "t", *columns) if c not in features.columns]
    if missing:
        raise SchemaError(f"features table lacks column(s) {', '.join(missing)}")
    fps = fps or infer_fps(features)
    df = features.sort_values(["track_id", "t"], kind="stable")
    values = df[list(columns)].to_numpy(dtype=np.float64, na_value=0.0)
    t = df["t"].to_numpy(dtype=np.float64)
    ids = df["track_id"].to_numpy()
    new_track = np.r_[True, ids[1:] != ids[:-1]]
    gap = np.r_[False, np.diff(t) > 1.5 / fps]
    starts = np.flatnonzero(new_track | gap)
    bounds = np.r_[starts, len(df)]
    if group_by == "clip":
        scenes = df["scene"].to_numpy()
        groups = [_clip(str(scenes[s])) for s in starts]
    else:
        groups = [str(ids[s]).split("#", 1)[0] for s in starts]
    arrays = [values[a:b] for a, b in itertools.pairwise(bounds)]
    return groups, arrays


def _clip(scene: str) -> str:
    """The recording of a scene: ``a/b/veh3`` → ``a/b``; other scenes are their own clip."""
    head, _, tail = scene.rpartition("/")
    return head if head and tail.startswith("veh") else scene


def infer_fps(features: pd.DataFrame) -> float:
    """Frame rate of a features table: the inverse median time step within tracks (Hz)."""
    df = features.sort_values(["track_id", "t"], kind="stable")
    same = df["track_id"].to_numpy()[1:] == df["track_id"].to_numpy()[:-1]
    dt = np.diff(df["t"].to_numpy(dtype=np.float64))[same]
    dt = dt[dt > 0]
    if len(dt) == 0:
        raise InputError("features table has no track with two or more frames")
    return float(np.round(1.0 / np.median(dt), 6))


def make_windows(
    groups: Sequence[str],
    arrays: Sequence[np.ndarray],
    t_pred: int,
    min_obs: int,
    max_obs: int,
) -> Windows:
    """All windows of the given tracks for horizon ``t_pred``.

    Args:
        groups: Track id of each array.
        arrays: ``(len, c)`` per-track rows; columns 0 and 1 are ``x, y``.
        t_pred: Prediction horizon (frames).
        min_obs: Observed frames of the first window of a track (paper: 4).
        max_obs: Most recent frames kept as history.

    Returns:
        The windows, in track order then time order.
    """
    if min_obs > max_obs:
        raise ValueError(f"min_obs ({min_obs}) must not exceed max_obs ({max_obs})")
    channels = arrays[0].shape[1] if len(arrays) else 2
    hist, lens, fut, grp = [], [], [], []
    for gid, arr in zip(groups, arrays, strict=True):
        n = len(arr) - t_pred - min_obs + 1
        if n <= 0:
            continue
        ends = np.arange(min_obs - 1, min_obs - 1 + n)  # index of the last observed row
        starts = np.maximum(ends - max_obs + 1, 0)
        offsets = np.arange(-max_obs + 1, 1)
        rows = np.maximum(ends[:, None] + offsets[None, :], starts[:, None])  # pad with oldest
        hist.append(arr[rows])
        lens.append(ends - starts + 1)
        fut.append(arr[ends[:, None] + np.arange(1, t_pred + 1)[None, :], :2])
        grp.append(np.full(n, gid, dtype=object))
    if not hist:
        return Windows(
            np.zeros((0, max_obs, channels)),
            np.zeros(0, dtype=np.int64),
            np.zeros((0, t_pred, 2)),
            np.zeros(0, dtype=object),
        )
    return Windows(
        np.concatenate(hist),
        np.concatenate(lens).astype(np.int64),
        np.concatenate(fut),
        np.concatenate(grp),
    )


def group_folds(
    groups: np.ndarray, folds: int, repeats: int, seed: int
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """Seeded k-fold splits grouped by track, repeated with reshuffled groups.

    Groups are taken in a seeded random order, each to the fold with the fewest windows so far, so
    folds are balanced in windows and no group is split.

    Args:
        groups: Group (track) of each window.
        folds: Number of folds k.
        repeats: Number of repeats, each with a different shuffle.
        seed: Seed of the shuffles.

    Yields:
        ``(repeat, fold, train_index, test_index)``.

    Raises:
        InputError: Fewer groups than folds.
    """
    unique, inverse, counts = np.unique(groups.astype(str), return_inverse=True, return_counts=True)
    if len(unique) < folds:
        raise InputError(f"only {len(unique)} track(s) with a full window; need >= {folds} folds")
    rng = np.random.default_rng(seed)
    for rep in range(repeats):
        order = rng.permutation(len(unique))
        fold_of = np.empty(len(unique), dtype=np.int64)
        load = np.zeros(folds, dtype=np.int64)
        for g in order:
            k = int(np.argmin(load))
            fold_of[g] = k
            load[k] += counts[g]
        window_fold = fold_of[inverse]
        for k in range(folds):
            test = np.flatnonzero(window_fold == k)
            train = np.flatnonzero(window_fold != k)
            yield rep, k, train, test
