"""The ADE/FDE study of paper section 3.2 (Fig. 7): k-fold CV grouped by track, T_pred = 1..8.

The LSTM and the constant-velocity baseline are scored on exactly the same test windows of the
same folds. With ``study_mode: slice`` one network per fold is trained for the largest horizon and
its first ``T`` outputs are scored for every ``T``; with ``per_horizon`` (the paper's protocol) a
network is trained for each ``T``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from prlp.config import TrajectoryParams
from prlp.trajectory.baseline import ConstantVelocityPredictor
from prlp.trajectory.training import feature_windows, fit_windows
from prlp.trajectory.windows import Windows, group_folds


def displacement_errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-window ADE (mean Euclidean error over the horizon) and FDE (final-step error), m."""
    dist = np.linalg.norm(pred - true, axis=-1)
    return dist.mean(axis=1), dist[:, -1]


def evaluate_study(
    features: pd.DataFrame,
    params: TrajectoryParams,
    seed: int,
    dataset: str,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Cross-validated ADE/FDE of the LSTM and the constant-velocity baseline per horizon.

    Windows are those of each horizon ``T`` (observe the first 4.. frames, predict ``T``), split
    into ``params.folds`` folds grouped by track (a test track never contributes a training
    window). Folds are drawn once over the tracks of the shortest horizon, which holds every
    track of the longer ones, so the split is the same for every ``T``.
    Errors are pooled over the test windows of all folds and repeats.

    Args:
        features: Features table of one dataset.
        params: The ``trajectory`` section of params.yaml.
        seed: Seed of fold shuffles and training.
        dataset: Dataset name (recorded in the result).
        progress: Called with a short message after each trained model.

    Returns:
        ``{"t_pred", "t_pred_study", "ade": {"lstm", "cv"}, "fde": {"lstm", "cv"}, "n_windows",
        "n_tracks", "folds", "repeats", "study_mode"}``; lists follow ``t_pred_study``. No timings:
        the result is a DVC metrics entry and must be byte-identical run after run.
    """
    horizons = sorted(params.t_pred_study)
    t_max = horizons[-1]
    by_t = {t: feature_windows(features, params, t) for t in horizons}
    _, fps, columns = by_t[t_max]
    base = by_t[horizons[0]][0]  # the largest window set; every other is a subset of tracks
    sums = {m: {t: np.zeros(2) for t in horizons} for m in ("lstm", "cv")}
    counts = dict.fromkeys(horizons, 0)
    for rep, fold, _train, test in group_folds(base.groups, params.folds, params.repeats, seed):
        test_tracks = set(base.groups[test].tolist())
        fold_seed = seed + 1000 * rep + fold
        sliced = None
        if params.study_mode == "slice":
            sliced = fit_windows(
                _select(by_t[t_max][0], test_tracks, train=True),
                params,
                fold_seed,
                fps=fps,
                columns=columns,
            )
            if progress:
                progress(f"{dataset}: repeat {rep + 1} fold {fold + 1} (T_pred={t_max})")
        for t in horizons:
            wins = by_t[t][0]
            test_w = _select(wins, test_tracks, train=False)
            if len(test_w) == 0:
                continue
            if sliced is None:
                model = fit_windows(
                    _select(wins, test_tracks, train=True),
                    params,
                    fold_seed,
                    fps=fps,
                    columns=columns,
                )
                pred = model.predict_padded(test_w.history, test_w.lengths)
                if progress:
                    progress(f"{dataset}: repeat {rep + 1} fold {fold + 1} T_pred={t}")
            else:
                pred = sliced.predict_padded(test_w.history, test_w.lengths)[:, :t]
            cv = ConstantVelocityPredictor(t, fps, columns).predict(test_w.histories())
            for name, p in (("lstm", pred), ("cv", cv)):
                ade, fde = displacement_errors(p, test_w.future)
                sums[name][t] += (ade.sum(), fde.sum())
            counts[t] += len(test_w)
    ade = {m: [float(sums[m][t][0] / counts[t]) for t in horizons] for m in sums}
    fde = {m: [float(sums[m][t][1] / counts[t]) for t in horizons] for m in sums}
    return {
        "t_pred": params.t_pred,
        "t_pred_study": horizons,
        "ade": ade,
        "fde": fde,
        "n_windows": [len(by_t[t][0]) for t in horizons],
        "n_tracks": len(np.unique(base.groups.astype(str))),
        "folds": params.folds,
        "repeats": params.repeats,
        "study_mode": params.study_mode,
    }


def _select(windows: Windows, tracks: set[str], *, train: bool) -> Windows:
    """Windows of tracks outside (``train``) or inside (test) ``tracks``."""
    inside = np.fromiter((g in tracks for g in windows.groups), dtype=bool, count=len(windows))
    return windows.take(np.flatnonzero(~inside if train else inside))
