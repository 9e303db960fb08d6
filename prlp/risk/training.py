"""The classifier study of Tables II/III: CV accuracy and speed per kernel, best kernel's fit.

CV accuracy and prediction speed of every kernel, the choice of the best kernel, and its final
fit with Platt probabilities. ``prlp risk train`` runs the CV under the one protocol
(:mod:`prlp.protocol`): ``risk.classifier.folds`` folds grouped by ``risk.group_by`` (scenes),
``risk.repeats`` repeats, the accuracy of every fold kept beside the mean. The labels are the
level definition of ``clusters.json`` (what the classifier must reproduce); the end-to-end
evaluation (:mod:`prlp.risk.evaluation`) refits that definition on the training folds as well.

**Best kernel rule**: the cheapest kernel (fewest multiply-adds per prediction,
:func:`prediction_cost`) whose CV accuracy is within ``accuracy_tolerance`` of the most accurate
one. The paper exports the most accurate; a difference below the tolerance is CV noise, while the
cost differs by orders of magnitude. Counting operations instead of timing keeps the choice
deterministic (timings vary run to run).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold, cross_val_predict

from prlp.config import ClassifierParams
from prlp.errors import InputError, located
from prlp.protocol import fold_summary
from prlp.risk.classifier import LevelClassifier, fit_platt, make_svm
from prlp.risk.fast_svm import ovo, vote
from prlp.risk.kernel_study import prediction_speed
from prlp.risk.symmetry import embed_states


@dataclass
class KernelResult:
    """CV accuracy (mean over folds when grouped, with their spread) and speeds of one kernel."""

    accuracy: float
    obs_per_s: float
    obs_per_s_sklearn: float
    n_support: int
    folds: dict[str, Any] | None = None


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
    features: tuple[str, ...], platt: bool = False, mirror: bool = False,
) -> LevelClassifier:  # fmt: skip
    """Fit one kernel on (a subsample of) raw states; Platt probabilities from CV when asked.

    With ``mirror`` the states are embedded mirror-canonically (:mod:`prlp.risk.symmetry`)
    before fitting and the returned classifier embeds its inputs the same way.
    """
    take = subsample(y, params.max_train_states, seed)
    x, y = embed_states(x[take], features, mirror), y[take]
    pipe = make_svm(kernel, params.c, x.shape[1], seed)
    if len(np.unique(y)) < 2:
        raise InputError("need at least two levels to train a classifier")
    prob_a = prob_b = None
    if platt:
        classes = np.unique(y)
        dec = _cv_decision(pipe, x, y, params.folds, seed)
        prob_a, prob_b = fit_platt(dec, np.searchsorted(classes, y), len(classes))
    pipe.fit(x, y)
    return LevelClassifier(pipe, kernel, features, prob_a, prob_b, mirror)


def _cv_decision(pipe: Any, x: np.ndarray, y: np.ndarray, folds: int, seed: int) -> np.ndarray:
    min_count = int(np.unique(y, return_counts=True)[1].min())
    cv = StratifiedKFold(n_splits=max(2, min(folds, min_count)), shuffle=True, random_state=seed)
    dec = cross_val_predict(pipe, x, y, cv=cv, method="decision_function")
    return ovo(dec, len(np.unique(y)))


def _grouped_cv(
    kernel: str,
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    params: ClassifierParams,
    repeats: int,
    seed: int,
) -> tuple[np.ndarray, list[float]]:
    """Scene-grouped, repeated CV of one kernel (:func:`prlp.protocol.grouped_folds`).

    Returns:
        Out-of-fold one-vs-one decision values of the first repeat (every row once; for Platt)
        and the accuracy of every (repeat, fold).
    """
    from prlp.protocol import grouped_folds

    classes = np.unique(y)
    y_idx = np.searchsorted(classes, y)
    n_pairs = len(classes) * (len(classes) - 1) // 2
    dec = np.zeros((len(y), n_pairs))
    accuracies: list[float] = []
    for fold in grouped_folds(groups, params.folds, repeats, seed):
        take = fold.train[subsample(y[fold.train], params.max_train_states, seed + fold.fold)]
        present = np.unique(y[take])
        pipe = make_svm(kernel, params.c, x.shape[1], seed)
        if len(present) < 2:
            pred_idx = np.full(len(fold.test), np.searchsorted(classes, present[0]))
        else:
            pipe.fit(x[take], y[take])
            fold_dec = ovo(pipe.decision_function(x[fold.test]), len(present))
            pred_idx = np.searchsorted(classes, present[vote(fold_dec, len(present))])
            if fold.repeat == 0 and len(present) == len(classes):
                dec[fold.test] = fold_dec
        accuracies.append(float(np.mean(pred_idx == y_idx[fold.test])))
    return dec, accuracies


def require_levels(
    y: np.ndarray, min_per_level: int, source: str | Path | None, what: str = "states"
) -> None:
    """Refuse training data with fewer than two levels or a level with too few states.

    Raises:
        InputError: One line naming ``source``.
    """
    names, counts = np.unique(np.asarray(y).astype(str), return_counts=True)
    if len(names) < 2:
        raise InputError(
            located(source, f"{what} hold {len(names)} risk level(s); need at least two to train")
        )
    small = [f"{n} ({c})" for n, c in zip(names, counts, strict=True) if c < min_per_level]
    if small:
        raise InputError(
            located(
                source,
                f"too few {what} of level(s) {', '.join(small)}; need at least {min_per_level} "
                "each (risk.min_states_per_cluster)",
            )
        )


def classifier_study(
    x: np.ndarray,
    y: np.ndarray,
    params: ClassifierParams,
    seed: int,
    features: tuple[str, ...],
    progress: Callable[[str], None] | None = None,
    groups: np.ndarray | None = None,
    repeats: int = 1,
    mirror: bool = False,
) -> tuple[dict[str, KernelResult], str, LevelClassifier]:
    """CV accuracy and speed of every kernel; the best kernel refitted with probabilities.

    With ``groups`` (scene labels, :func:`prlp.protocol.scene_groups`) the CV is the one
    protocol's: ``params.folds`` scene-grouped folds, ``repeats`` repeats, per-fold accuracies
    kept (:attr:`KernelResult.folds`); without, a stratified k-fold over states (the paper's).

    Args:
        x: States (n, d).
        y: Level names (n,).
        params: ``risk.classifier`` parameters.
        seed: Random seed.
        features: Names of the columns of ``x``.
        progress: Called with a message before each kernel.
        groups: CV group of every row; None = stratified folds over states.
        repeats: Repeats of the grouped folds.
        mirror: Embed the (raw) states mirror-canonically (:mod:`prlp.risk.symmetry`), in the
            CV and in the returned classifier.

    Returns:
        Results per kernel, the best kernel's name and its fitted classifier (with Platt
        probabilities from its CV decision values).

    Raises:
        InputError: Fewer than two levels (or fewer groups than folds).
    """
    y = np.asarray(y).astype(str)
    x = embed_states(x, features, mirror)
    take = subsample(y, params.max_train_states, seed) if groups is None else np.arange(len(y))
    xs, ys = x[take], y[take]
    classes = np.unique(ys)
    if len(classes) < 2:
        raise InputError("need at least two levels to train a classifier")
    y_idx = np.searchsorted(classes, ys)
    results: dict[str, KernelResult] = {}
    decisions: dict[str, np.ndarray] = {}
    fitted: dict[str, LevelClassifier] = {}
    for kernel in params.kernels:
        if progress:
            progress(kernel)
        fold_acc: list[float] = []
        if groups is None:
            dec = _cv_decision(
                make_svm(kernel, params.c, xs.shape[1], seed), xs, ys, params.folds, seed
            )
            accuracy = float(np.mean(vote(dec, len(classes)) == y_idx))
        else:
            dec, fold_acc = _grouped_cv(kernel, xs, ys, np.asarray(groups), params, repeats, seed)
            accuracy = float(np.mean(fold_acc))
        fit_rows = subsample(ys, params.max_train_states, seed)
        pipe = make_svm(kernel, params.c, xs.shape[1], seed).fit(xs[fit_rows], ys[fit_rows])
        clf = LevelClassifier(pipe, kernel, features, mirror=mirror)
        sk_rows = params.speed_rows if kernel != "gaussian" else max(1000, params.speed_rows // 10)
        results[kernel] = KernelResult(
            accuracy=accuracy,
            obs_per_s=prediction_speed(clf.predict, x, params.speed_rows, seed),
            obs_per_s_sklearn=prediction_speed(pipe.predict, x, sk_rows, seed, repeats=1),
            n_support=int(pipe.named_steps["svc"].support_.size),
            folds=fold_summary(fold_acc) if fold_acc else None,
        )
        decisions[kernel], fitted[kernel] = dec, clf
    best_acc = max(r.accuracy for r in results.values())
    near = [k for k, r in results.items() if r.accuracy >= best_acc - params.accuracy_tolerance]
    best = min(near, key=lambda k: (prediction_cost(fitted[k]), k))
    prob_a, prob_b = fit_platt(decisions[best], y_idx, len(classes))
    chosen = fitted[best]
    return results, best, LevelClassifier(chosen.pipeline, best, features, prob_a, prob_b, mirror)
