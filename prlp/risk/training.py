"""The classifier study of Tables II/III: CV accuracy and speed per kernel, best kernel's fit.

5-fold CV accuracy and prediction speed of every kernel, the choice of the best kernel, and its
final fit with Platt probabilities.

**Best kernel rule**: the cheapest kernel (fewest multiply-adds per prediction,
:func:`prediction_cost`) whose CV accuracy is within ``accuracy_tolerance`` of the most accurate
one. The paper exports the most accurate; a difference below the tolerance is CV noise, while the
cost differs by orders of magnitude. Counting operations instead of timing keeps the choice
deterministic (timings vary run to run).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold, cross_val_predict

from prlp.config import ClassifierParams
from prlp.risk.classifier import LevelClassifier, fit_platt, make_svm, ovo, prediction_speed, vote


@dataclass
class KernelResult:
    """CV accuracy and speeds of one kernel."""

    accuracy: float
    obs_per_s: float
    obs_per_s_sklearn: float
    n_support: int


def prediction_cost(classifier: LevelClassifier) -> int:
    """Multiply-adds per prediction, a deterministic stand-in for speed when choosing a kernel.

    Closed-form (linear/polynomial) kernels cost ``n_terms × n_pairs``; kernels evaluated over
    support vectors cost ``n_SV × n_features``.
    """
    if classifier.fast_ is not None:
        return int(classifier.fast_.weights_.size)
    svc = classifier.svc_
    return int(svc.support_vectors_.size)


def subsample(y: np.ndarray, limit: int, seed: int) -> np.ndarray:
    """Row indices of a seeded random subsample of at most ``limit`` rows (sorted)."""
    if len(y) <= limit:
        return np.arange(len(y))
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(len(y), size=limit, replace=False))


def fit_classifier(
    x: np.ndarray, y: np.ndarray, kernel: str, params: ClassifierParams, seed: int,
    features: tuple[str, ...], platt: bool = False,
) -> LevelClassifier:  # fmt: skip
    """Fit one kernel on (a subsample of) the states; Platt probabilities from CV when asked."""
    take = subsample(y, params.max_train_states, seed)
    x, y = x[take], y[take]
    pipe = make_svm(kernel, params.c, x.shape[1], seed)
    if len(np.unique(y)) < 2:
        raise ValueError("need at least two levels to train a classifier")
    prob_a = prob_b = None
    if platt:
        classes = np.unique(y)
        dec = _cv_decision(pipe, x, y, params.folds, seed)
        prob_a, prob_b = fit_platt(dec, np.searchsorted(classes, y), len(classes))
    pipe.fit(x, y)
    return LevelClassifier(pipe, kernel, features, prob_a, prob_b)


def _cv_decision(pipe: Any, x: np.ndarray, y: np.ndarray, folds: int, seed: int) -> np.ndarray:
    min_count = int(np.unique(y, return_counts=True)[1].min())
    cv = StratifiedKFold(n_splits=max(2, min(folds, min_count)), shuffle=True, random_state=seed)
    dec = cross_val_predict(pipe, x, y, cv=cv, method="decision_function")
    return ovo(dec, len(np.unique(y)))


def classifier_study(
    x: np.ndarray,
    y: np.ndarray,
    params: ClassifierParams,
    seed: int,
    features: tuple[str, ...],
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, KernelResult], str, LevelClassifier]:
    """CV accuracy and speed of every kernel; the best kernel refitted with probabilities.

    Args:
        x: States (n, d).
        y: Level names (n,).
        params: ``risk.classifier`` parameters.
        seed: Random seed.
        features: Names of the columns of ``x``.
        progress: Called with a message before each kernel.

    Returns:
        Results per kernel, the best kernel's name and its fitted classifier (with Platt
        probabilities from its CV decision values).
    """
    take = subsample(y, params.max_train_states, seed)
    xs, ys = x[take], np.asarray(y)[take].astype(str)
    classes = np.unique(ys)
    if len(classes) < 2:
        raise ValueError("need at least two levels to train a classifier")
    y_idx = np.searchsorted(classes, ys)
    results: dict[str, KernelResult] = {}
    decisions: dict[str, np.ndarray] = {}
    fitted: dict[str, LevelClassifier] = {}
    for kernel in params.kernels:
        if progress:
            progress(kernel)
        pipe = make_svm(kernel, params.c, xs.shape[1], seed)
        dec = _cv_decision(pipe, xs, ys, params.folds, seed)
        pipe.fit(xs, ys)
        clf = LevelClassifier(pipe, kernel, features)
        sk_rows = params.speed_rows if kernel != "gaussian" else max(1000, params.speed_rows // 10)
        results[kernel] = KernelResult(
            accuracy=float(np.mean(vote(dec, len(classes)) == y_idx)),
            obs_per_s=prediction_speed(clf.predict, x, params.speed_rows, seed),
            obs_per_s_sklearn=prediction_speed(pipe.predict, x, sk_rows, seed, repeats=1),
            n_support=int(pipe.named_steps["svc"].support_.size),
        )
        decisions[kernel], fitted[kernel] = dec, clf
    best_acc = max(r.accuracy for r in results.values())
    near = [k for k, r in results.items() if r.accuracy >= best_acc - params.accuracy_tolerance]
    best = min(near, key=lambda k: (prediction_cost(fitted[k]), k))
    prob_a, prob_b = fit_platt(decisions[best], y_idx, len(classes))
    chosen = fitted[best]
    return results, best, LevelClassifier(chosen.pipeline, best, features, prob_a, prob_b)
