"""End-to-end evaluation of future risk-level sequences (paper section 3.4, Fig. 14).

Folds are grouped by track. In every fold the trajectory model (LSTM via
:func:`prlp.trajectory.fit_lstm`, or constant velocity) and Φ_all (and Φ_ttc) are fitted on the
training tracks only; the held-out tracks' predicted levels at horizons ``k = 1..t_pred`` are
compared with the levels of their true future states (the S_all clustering labels: the level
definition, learned without supervision on the whole dataset as in the paper).

Reported: accuracy, confusion matrix (rows = true level, columns = predicted, in
:data:`prlp.LEVELS` order), per-level miss rate (share of a true level predicted as another: the
paper's target-class error), accuracy per horizon and on *level-change* pairs (true level at
``t + k`` differs from the level at ``t``), for the model and two baselines that share its Φ_all:

* ``cv``: constant-velocity trajectories instead of the LSTM;
* ``persistence``: the level of the current observed state, repeated for every horizon.

Φ_ttc (``ttc_only``) is scored against the same S_all truth, to show what TTC alone misses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from prlp import LEVELS
from prlp.config import Params
from prlp.predictor import RiskPredictor, StatePredictions
from prlp.risk.naming import STATE_COLUMNS
from prlp.risk.training import fit_classifier
from prlp.trajectory import ConstantVelocityPredictor, group_folds


def score(true: np.ndarray, pred: np.ndarray, current: np.ndarray) -> dict[str, Any]:
    """Accuracy, confusion, per-level miss rate and level-change accuracy.

    Args:
        true: True future levels (m,).
        pred: Predicted levels (m,).
        current: True level of the observed state each prediction starts from (m,).

    Returns:
        ``{"accuracy", "labels", "confusion", "error", "change_accuracy", "n", "n_change"}``.
    """
    index = {name: i for i, name in enumerate(LEVELS)}
    t = np.array([index[v] for v in true])
    p = np.array([index[v] for v in pred])
    confusion = np.zeros((len(LEVELS), len(LEVELS)), dtype=np.int64)
    np.add.at(confusion, (t, p), 1)
    support = confusion.sum(axis=1)
    error = {
        level: float(1 - confusion[i, i] / support[i])
        for i, level in enumerate(LEVELS)
        if support[i]
    }
    change = true != current
    return {
        "accuracy": float(np.mean(t == p)) if len(t) else float("nan"),
        "labels": list(LEVELS),
        "confusion": confusion.tolist(),
        "error": error,
        "change_accuracy": float(np.mean(true[change] == pred[change])) if change.any() else None,
        "n": len(t),
        "n_change": int(change.sum()),
    }


@dataclass
class FoldOutput:
    """True and predicted levels of the valid (origin, k) pairs of one fold."""

    true: np.ndarray
    current: np.ndarray
    k: np.ndarray
    preds: dict[str, np.ndarray]
    timeline: pd.DataFrame


def _collect(sp: StatePredictions, truth: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    valid = sp.target >= 0
    levels = sp.table[truth].to_numpy().astype(str)
    true = levels[sp.target[valid]]
    current = np.broadcast_to(levels[sp.origin][:, None], sp.target.shape)[valid]
    k = np.broadcast_to(np.arange(1, sp.target.shape[1] + 1)[None, :], sp.target.shape)[valid]
    return true, current, k


def _timeline(sp: StatePredictions, sp_ttc: np.ndarray | None) -> pd.DataFrame:
    """Per-origin rows of the test track with the most true level changes (Fig. 13)."""
    table = sp.table
    levels = table["level"].to_numpy().astype(str)
    ids = table["track_id"].to_numpy().astype(str)
    changes = (
        pd.Series(np.r_[False, (levels[1:] != levels[:-1]) & (ids[1:] == ids[:-1])])
        .groupby(ids)
        .sum()
    )
    track = str(changes.idxmax())
    rows = np.flatnonzero(ids[sp.origin] == track)
    origin = sp.origin[rows]
    out = pd.DataFrame(
        {
            "track_id": track,
            "frame": table["frame"].to_numpy()[origin],
            "t": table["t"].to_numpy()[origin],
            "x": table["x"].to_numpy()[origin],
            "y": table["y"].to_numpy()[origin],
            "level_true": levels[origin],
        }
    )
    for k in range(sp.levels.shape[1]):
        out[f"pred_x_{k + 1}"] = sp.states[rows, k, 0]
        out[f"pred_y_{k + 1}"] = sp.states[rows, k, 1]
        out[f"level_{k + 1}"] = sp.levels[rows, k]
        if sp_ttc is not None:
            out[f"level_ttc_{k + 1}"] = sp_ttc[rows, k]
    return out


def evaluate_risk(
    features: pd.DataFrame,
    labels: pd.DataFrame,
    params: Params,
    kernel: str,
    kernel_ttc: str | None = None,
    trajectory: str = "lstm",
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """Track-grouped k-fold evaluation of the composed predictor and its baselines.

    Args:
        features: Features table.
        labels: ``track_id, frame, level, level_ttc`` per state (from ``prlp risk cluster``).
        params: All parameters (``trajectory``, ``risk``, ``features.ttc_cap_s``, ``seed``).
        kernel: Kernel of Φ_all (the classifier study's best).
        kernel_ttc: Kernel of Φ_ttc (None = skip Φ_ttc).
        trajectory: ``lstm`` (fitted per fold) or ``cv``.
        progress: Called with a message at each fold.

    Returns:
        The metrics (DESIGN.md ``risk.json`` entry plus ``baselines``, ``ttc_only``,
        ``per_horizon``, ``change_accuracy``) and the Fig. 13 timeline of one track.
    """
    data = features.merge(
        labels[["track_id", "frame", "level", "level_ttc"]], on=["track_id", "frame"]
    )
    if len(data) != len(features):
        raise ValueError(f"labels cover {len(data)} of {len(features)} feature rows")
    seed, tp, rp = params.seed, params.trajectory, params.risk
    from prlp.trajectory.windows import infer_fps

    fps = infer_fps(data)
    tracks = data["track_id"].astype(str).to_numpy()
    outputs: list[FoldOutput] = []
    for _, fold, train_rows, test_rows in group_folds(tracks, rp.folds, 1, seed):
        if progress:
            progress(f"fold {fold + 1}/{rp.folds}")
        train, test = data.iloc[train_rows], data.iloc[test_rows]
        if trajectory == "lstm":
            from prlp.trajectory import fit_lstm

            model: Any = fit_lstm(train, tp, seed)
        else:
            model = ConstantVelocityPredictor(t_pred=tp.t_pred, fps=fps)
        cv_model = ConstantVelocityPredictor(
            t_pred=tp.t_pred, fps=model.fps, input_columns=tuple(model.input_columns)
        )
        states = train[list(STATE_COLUMNS)].to_numpy(dtype=float)
        phi = fit_classifier(
            states,
            train["level"].to_numpy().astype(str),
            kernel,
            rp.classifier,
            seed,
            STATE_COLUMNS,
        )
        phi_ttc = None
        if kernel_ttc is not None:
            phi_ttc = fit_classifier(
                states[:, 4:5], train["level_ttc"].to_numpy().astype(str), kernel_ttc,
                rp.classifier, seed, ("ttc",),
            )  # fmt: skip
        common = {
            "min_obs": tp.min_obs,
            "max_obs": tp.max_obs,
            "ttc_cap_s": params.features.ttc_cap_s,
        }
        sp = RiskPredictor(model, phi, phi_ttc, **common).predict_states(test)
        sp_cv = RiskPredictor(cv_model, phi, **common).predict_states(test)
        true, current, k = _collect(sp, "level")
        valid = sp.target >= 0
        current_states = sp.table[list(STATE_COLUMNS)].to_numpy(dtype=float)[sp.origin]
        persist = np.repeat(phi.predict(current_states)[:, None], sp.target.shape[1], axis=1)
        preds = {
            "model": sp.levels[valid],
            "cv": sp_cv.levels[valid],
            "persistence": persist[valid],
        }
        if sp.levels_ttc is not None:
            preds["ttc_only"] = sp.levels_ttc[valid]
        outputs.append(FoldOutput(true, current, k, preds, _timeline(sp, sp.levels_ttc)))
    true = np.concatenate([o.true for o in outputs])
    current = np.concatenate([o.current for o in outputs])
    ks = np.concatenate([o.k for o in outputs])
    pred = {name: np.concatenate([o.preds[name] for o in outputs]) for name in outputs[0].preds}
    metrics = score(true, pred["model"], current)
    metrics["trajectory"] = trajectory
    metrics["kernel"] = kernel
    metrics["per_horizon"] = {
        str(k): float(np.mean(true[ks == k] == pred["model"][ks == k])) for k in np.unique(ks)
    }
    metrics["baselines"] = {
        name: score(true, pred[name], current) for name in ("cv", "persistence")
    }
    if "ttc_only" in pred:
        metrics["ttc_only"] = score(true, pred["ttc_only"], current)
    changes = [
        (o.timeline["level_true"].to_numpy()[1:] != o.timeline["level_true"].to_numpy()[:-1]).sum()
        for o in outputs
    ]
    return metrics, outputs[int(np.argmax(changes))].timeline
