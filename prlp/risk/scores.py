"""Scoring of predicted against true risk-level sequences (paper section 3.4, Fig. 14).

Used by the end-to-end evaluation (:mod:`prlp.risk.evaluation`) on the pooled (origin, horizon)
pairs of every fold: accuracy, balanced accuracy, macro-F1, confusion matrix (rows = true,
columns = predicted, in :data:`prlp.LEVELS` order), per-level miss rate (``error``: share of a
true level predicted as another, the paper's target-class error), level-change accuracy (true
level at ``t + k`` differs from the level at ``t``), recall of transitions into the risky levels
(:data:`RISKY`), bootstrap confidence intervals over groups (scenes) of a rate and of a paired
difference of two rates, and the warning lead time of Dangerous onsets.

**Warning lead time**: for every true Dangerous onset (a frame labelled Dangerous whose previous
frame in the segment is not), the largest ``L`` in ``1..t_pred`` such that the prediction made
``L`` frames before the onset says Dangerous for the onset frame; 0 when no earlier prediction
does (the onset was not warned of).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prlp import LEVELS

RISKY = ("Dangerous", "Alert")


def score(true: np.ndarray, pred: np.ndarray, current: np.ndarray) -> dict[str, Any]:
    """Accuracy, balanced accuracy, macro-F1, confusion, miss rates, change and transition scores.

    Args:
        true: True future levels (m,).
        pred: Predicted levels (m,).
        current: True level of the observed state each prediction starts from (m,).

    Returns:
        ``{"accuracy", "balanced_accuracy", "macro_f1", "labels", "confusion", "error",
        "change_accuracy", "transition_recall", "false_warning", "missed_warning",
        "dangerous_precision", "n", "n_change"}``; ``false_warning`` is the share of truly safe
        states predicted Dangerous or Alert, ``missed_warning`` the share of truly risky
        (Dangerous or Alert) states predicted safe (no warning at all: a true Alert called
        Dangerous is an Alert miss but still a warning), ``dangerous_precision`` the share of
        Dangerous calls that were Dangerous.
    """
    index = {name: i for i, name in enumerate(LEVELS)}
    true, pred, current = (np.asarray(a).astype(str) for a in (true, pred, current))
    t = np.array([index[v] for v in true], dtype=np.int64)
    p = np.array([index[v] for v in pred], dtype=np.int64)
    confusion = np.zeros((len(LEVELS), len(LEVELS)), dtype=np.int64)
    np.add.at(confusion, (t, p), 1)
    support, predicted = confusion.sum(axis=1), confusion.sum(axis=0)
    hit = np.diag(confusion)
    error = {level: float(1 - hit[i] / support[i]) for i, level in enumerate(LEVELS) if support[i]}
    recall = [hit[i] / support[i] for i in range(len(LEVELS)) if support[i]]
    f1 = [
        2 * hit[i] / (support[i] + predicted[i])
        for i in range(len(LEVELS))
        if support[i] + predicted[i]
    ]
    change = true != current
    safe = ~np.isin(true, RISKY)
    # false warnings: truly safe states called Dangerous or Alert (what more warnings cost)
    false_warning = float(np.mean(np.isin(pred[safe], RISKY))) if safe.any() else None
    missed_warning = float(np.mean(~np.isin(pred[~safe], RISKY))) if (~safe).any() else None
    called = pred == "Dangerous"
    dangerous_precision = float(np.mean(true[called] == "Dangerous")) if called.any() else None
    transition = {}
    for level in RISKY:
        into = change & (true == level)
        transition[level] = float(np.mean(pred[into] == level)) if into.any() else None
    return {
        "accuracy": float(np.mean(t == p)) if len(t) else float("nan"),
        "balanced_accuracy": float(np.mean(recall)) if recall else float("nan"),
        "macro_f1": float(np.mean(f1)) if f1 else float("nan"),
        "labels": list(LEVELS),
        "confusion": confusion.tolist(),
        "error": error,
        "change_accuracy": float(np.mean(true[change] == pred[change])) if change.any() else None,
        "transition_recall": transition,
        "false_warning": false_warning,
        "missed_warning": missed_warning,
        "dangerous_precision": dangerous_precision,
        "n": len(t),
        "n_change": int(change.sum()),
    }


def bootstrap_rates(
    correct: np.ndarray, total: np.ndarray, n_boot: int, seed: int
) -> tuple[float | None, list[float | None]]:
    """A rate ``Σ correct / Σ total`` over groups and its 95 % bootstrap interval over groups.

    Args:
        correct: Per group (scene) count of correct predictions (G,).
        total: Per group count of predictions (G,).
        n_boot: Bootstrap resamples of the groups (with replacement).
        seed: Seed.

    Returns:
        The pooled rate and ``[low, high]`` (None when there is nothing to score).
    """
    correct, total = np.asarray(correct, float), np.asarray(total, float)
    if total.sum() == 0:
        return None, [None, None]
    rng = np.random.default_rng(seed)
    g = len(total)
    weights = rng.multinomial(g, np.full(g, 1.0 / g), size=n_boot).astype(float)
    num, den = weights @ correct, weights @ total
    rates = num[den > 0] / den[den > 0]
    lo, hi = np.percentile(rates, [2.5, 97.5]) if len(rates) else (np.nan, np.nan)
    return float(correct.sum() / total.sum()), [float(lo), float(hi)]


def bootstrap_difference(
    correct_a: np.ndarray, correct_b: np.ndarray, total: np.ndarray, n_boot: int, seed: int
) -> tuple[float | None, list[float | None]]:
    """Paired difference of two rates on the same pairs, with a bootstrap interval over groups.

    Args:
        correct_a: Per group count of correct predictions of the first predictor (G,).
        correct_b: Per group count of correct predictions of the second predictor (G,).
        total: Per group count of predictions, shared by both (G,).
        n_boot: Bootstrap resamples of the groups (with replacement).
        seed: Seed.

    Returns:
        The pooled difference ``rate_a - rate_b`` and its ``[low, high]`` 95 % interval (None
        when there is nothing to score).
    """
    total = np.asarray(total, float)
    if total.sum() == 0:
        return None, [None, None]
    a, b = np.asarray(correct_a, float), np.asarray(correct_b, float)
    rng = np.random.default_rng(seed)
    g = len(total)
    weights = rng.multinomial(g, np.full(g, 1.0 / g), size=n_boot).astype(float)
    den = weights @ total
    ok = den > 0
    diff = (weights @ a)[ok] / den[ok] - (weights @ b)[ok] / den[ok]
    lo, hi = np.percentile(diff, [2.5, 97.5])
    return float((a.sum() - b.sum()) / total.sum()), [float(lo), float(hi)]


def lead_times(
    origin: np.ndarray, target: np.ndarray, row_levels: np.ndarray, predicted: np.ndarray
) -> np.ndarray:
    """Warning lead time (frames) of every true Dangerous onset (module docstring).

    Args:
        origin: Row of each observed state (n,).
        target: Row ``k`` frames later, -1 past the segment end (n, T).
        row_levels: True level of every row of the table.
        predicted: Predicted levels (n, T).

    Returns:
        One lead time per onset that has at least one earlier prediction of it (0 = not warned).
    """
    t_pred = target.shape[1]
    position = np.full(len(row_levels), -1, dtype=np.int64)
    position[origin] = np.arange(len(origin))
    is_d = row_levels == "Dangerous"
    out = []
    for row in np.flatnonzero(is_d):
        if row == 0 or is_d[row - 1]:
            continue
        lead, seen = 0, False
        for ahead in range(1, t_pred + 1):
            o = row - ahead
            if o < 0 or position[o] < 0 or target[position[o], ahead - 1] != row:
                continue
            seen = True
            if predicted[position[o], ahead - 1] == "Dangerous":
                lead = ahead
        if seen:
            out.append(lead)
    return np.asarray(out, dtype=np.int64)


def lead_summary(leads: np.ndarray, fps: float) -> dict[str, Any]:
    """Share of onsets warned of and the mean and median lead time.

    Args:
        leads: Lead times in frames (:func:`lead_times`), 0 = not warned.
        fps: Frame rate, for the mean in seconds.

    Returns:
        ``{"n_onsets", "warned", "mean_frames", "median_frames", "mean_s"}`` (only the first
        four, with None values, when there is no onset).
    """
    if len(leads) == 0:
        return {"n_onsets": 0, "warned": None, "mean_frames": None, "median_frames": None}
    return {
        "n_onsets": len(leads),
        "warned": float(np.mean(leads > 0)),
        "mean_frames": float(leads.mean()),
        "median_frames": float(np.median(leads)),
        "mean_s": float(leads.mean() / fps),
    }
