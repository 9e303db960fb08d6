"""The ADE/FDE study of paper section 3.2 (Fig. 7) under the one evaluation protocol.

Protocol (:mod:`prlp.protocol`, shared with the SVM CV, the end-to-end evaluation and the gate):
folds grouped by ``trajectory.group_by`` (default ``scene``: a KITTI sequence, a VCI clip × ego
vehicle merged when egos share a pedestrian, a bag), ``folds`` folds repeated ``repeats`` times
with reshuffled groups. Folds are drawn once over the windows of the shortest horizon (which
hold every group of the longer ones), so every horizon is scored on the same split.

Two views (:mod:`prlp.history`): ``runtime`` — model inputs from the causal (past-only) columns,
the one the platform serves and the gate reads — and ``paper`` — inputs from the whole-track
LOWESS, as in the paper. The truth is the whole-track future in both. The LSTM and the
constant-velocity baseline are scored on exactly the same test windows of the same folds. With
``study_mode: slice`` one network per fold is trained for the largest horizon and its first
``T`` outputs are scored for every ``T``, but in the runtime view, whose audit chooses the served
model, a network trained for ``t_pred`` (as the served one is) is scored at ``t_pred``;
with ``per_horizon`` (the paper's protocol) a network is trained for each ``T``.

Each view reports pooled ADE/FDE (over all test windows of all folds and repeats: the
``ade``/``fde`` curves), the per-fold values with mean and spread (``per_fold``), and the per-fold
ratio LSTM/CV at ``t_pred``. The **served** trajectory model is chosen from the runtime view's
audit folds by :func:`choose_served`: the LSTM only when it beats constant velocity there, else
constant velocity, so the platform never serves a model worse than the baseline.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from prlp.config import TrajectoryParams
from prlp.errors import InputError, located
from prlp.parallel import map_folds
from prlp.protocol import fold_summary, grouped_folds, pedestrian_id
from prlp.trajectory.baseline import ConstantVelocityPredictor
from prlp.trajectory.training import feature_windows, fit_windows
from prlp.trajectory.windows import Windows

MODELS = ("lstm", "cv")
VIEWS = ("runtime", "paper")
SERVED_RULE = (
    "lstm when, in the runtime view at t_pred, its pooled ADE, its mean per-fold ADE and its "
    "mean per-fold ADE ratio are all below constant velocity's on the same windows; otherwise cv"
)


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
    views: tuple[str, ...] = VIEWS,
    source: str | Path | None = None,
    pool: pd.DataFrame | None = None,
    jobs: int = 1,
) -> dict[str, Any]:
    """Cross-validated ADE/FDE of the LSTM and constant velocity per horizon, in every view.

    Args:
        features: Features table of one dataset (whole-track and causal columns).
        params: The ``trajectory`` section of params.yaml.
        seed: Seed of fold shuffles and training.
        dataset: Dataset name (progress messages).
        progress: Called with a short message after each trained model.
        views: Views to study; the first (``runtime``) is the top level, the others go under
            ``views``.
        source: The features file, named in errors.
        pool: Features of *other* datasets added to every training fold (pooled training);
            never scored, so no test scene is ever trained on.
        jobs: Worker processes for the folds (:func:`prlp.parallel.map_folds`); the result
            does not depend on it.

    Returns:
        The first view's :func:`study_view` entry plus ``served`` (``"lstm"`` or ``"cv"``),
        ``selection`` (the audit figures and rule) and ``views`` (``{"paper": {...}}``). No
        timings: the result is a DVC metrics entry and must be byte-identical run after run.

    Raises:
        InputError: Fewer groups than folds, no track long enough for a window, or a ``pool``
            that holds a scene or a pedestrian of ``features`` (it would train on test scenes).
    """
    check_pool_disjoint(features, pool, source)
    results = {
        view: study_view(
            features,
            params,
            seed,
            view,
            dataset,
            progress,
            source,
            pool,
            jobs,
            chooses=view == views[0],
        )
        for view in views
    }
    out = dict(results[views[0]])
    served, selection = choose_served(out)
    out["served"] = served
    out["selection"] = selection
    for metric in ("ade", "fde"):
        out[metric] = dict(out[metric]) | {"served": list(out[metric][served])}
    if len(views) > 1:
        out["views"] = {view: results[view] for view in views[1:]}
    return out


def check_pool_disjoint(
    features: pd.DataFrame, pool: pd.DataFrame | None, source: str | Path | None = None
) -> None:
    """Refuse pooled training data that shares a scene or a pedestrian with the scored table.

    The pool is added to every training fold, so a scene in both would be trained on in the
    fold that tests it: the study would score a model on scenes it saw.

    Raises:
        InputError: Names up to three shared scenes (``dataset|scene``) or pedestrians.
    """
    if pool is None or not len(pool):
        return
    shared: list[str] = []
    for name, key in (("scene", _scene_keys), ("pedestrian", _pedestrian_keys)):
        both = sorted(key(features) & key(pool))
        if both:
            more = f" and {len(both) - 3} more" if len(both) > 3 else ""
            shared.append(f"{len(both)} {name}(s) ({', '.join(both[:3])}{more})")
    if shared:
        raise InputError(
            located(
                source,
                f"--pool shares {' and '.join(shared)} with the scored data: pooled training "
                "would train on the test scenes; pool other datasets or other drives only",
            )
        )


def _scene_keys(table: pd.DataFrame) -> set[str]:
    return set(table["dataset"].astype(str) + "|" + table["scene"].astype(str))


def _pedestrian_keys(table: pd.DataFrame) -> set[str]:
    return {pedestrian_id(t) for t in table["track_id"].astype(str).unique()}


def study_view(
    features: pd.DataFrame,
    params: TrajectoryParams,
    seed: int,
    view: str,
    dataset: str = "",
    progress: Callable[[str], None] | None = None,
    source: str | Path | None = None,
    pool: pd.DataFrame | None = None,
    jobs: int = 1,
    chooses: bool = True,
) -> dict[str, Any]:
    """The ADE/FDE study of one view (``pool``, ``jobs``: :func:`evaluate_study`).

    ``chooses``: this view's audit chooses the served model, so in ``slice`` mode its folds
    also train the ``t_pred`` network (:func:`_trained_horizons`); the other views' do not.

    Returns:
        ``{"view", "t_pred", "t_pred_study", "ade": {"lstm", "cv"}, "fde": {...}, "per_fold":
        {"ade": {model: [fold_summary per T]}, "fde": {...}}, "ratio_at_t_pred": fold_summary,
        "n_windows", "n_groups", "n_tracks", "group_by", "folds", "repeats", "study_mode"}``;
        lists follow ``t_pred_study``.
    """
    horizons = sorted(set(params.t_pred_study))
    t_max = horizons[-1]
    built = {t: feature_windows(features, params, t, view, source) for t in horizons}
    by_t = {t: w for t, (w, _, _) in built.items()}
    _, fps, columns = built[t_max]
    extra = None
    if pool is not None and len(pool):
        extra = {t: feature_windows(pool, params, t, view)[0] for t in horizons}
    base = by_t[horizons[0]]  # the largest window set; every other is a subset of its groups
    n_groups = len(np.unique(base.groups.astype(str)))
    if n_groups < params.folds:
        raise InputError(
            located(
                source,
                f"only {n_groups} {params.group_by} group(s) with a full window for "
                f"{params.folds} folds (trajectory.folds, trajectory.group_by)",
            )
        )
    splits = list(grouped_folds(base.groups, params.folds, params.repeats, seed))
    tasks = []
    for split in splits:
        test_groups = set(base.groups[split.test].astype(str).tolist())
        train_t = _trained_horizons(horizons, params, chooses)
        train = {t: _pooled(_select(by_t[t], test_groups, train=True), extra, t) for t in train_t}
        test = {t: _select(by_t[t], test_groups, train=False) for t in horizons}
        fold_seed = seed + 1000 * split.repeat + split.fold
        tasks.append((train, test, params, fold_seed, fps, columns))

    def done(i: int) -> None:
        if progress:
            rep, fold = splits[i].repeat, splits[i].fold
            progress(f"{dataset} {view}: repeat {rep + 1} fold {fold + 1} (T_pred={t_max})")

    fold_errors = map_folds(_split_errors, tasks, jobs, done)
    sums = {m: {t: np.zeros(2) for t in horizons} for m in MODELS}
    counts = dict.fromkeys(horizons, 0)
    folds_ade: dict[str, dict[int, list[float | None]]] = {
        m: {t: [] for t in horizons} for m in MODELS
    }
    folds_fde: dict[str, dict[int, list[float | None]]] = {
        m: {t: [] for t in horizons} for m in MODELS
    }
    ratios: list[float | None] = []
    for errors in fold_errors:  # combined in fold order: the same sums for any ``jobs``
        for t in horizons:
            if t not in errors:
                for m in MODELS:
                    folds_ade[m][t].append(None)
                    folds_fde[m][t].append(None)
                continue
            for name in MODELS:
                err_ade, err_fde = errors[t][name]
                sums[name][t] += (err_ade.sum(), err_fde.sum())
                folds_ade[name][t].append(float(err_ade.mean()))
                folds_fde[name][t].append(float(err_fde.mean()))
            counts[t] += len(errors[t]["lstm"][0])
            if t == params.t_pred:
                lstm, cv = float(errors[t]["lstm"][0].mean()), float(errors[t]["cv"][0].mean())
                ratios.append(lstm / cv if cv > 0 else None)
    ade = {m: [float(sums[m][t][0] / counts[t]) for t in horizons] for m in MODELS}
    fde = {m: [float(sums[m][t][1] / counts[t]) for t in horizons] for m in MODELS}
    return {
        "view": view,
        "t_pred": params.t_pred,
        "t_pred_study": horizons,
        "ade": ade,
        "fde": fde,
        "per_fold": {
            "ade": {m: [fold_summary(folds_ade[m][t]) for t in horizons] for m in MODELS},
            "fde": {m: [fold_summary(folds_fde[m][t]) for t in horizons] for m in MODELS},
        },
        "ratio_at_t_pred": fold_summary(ratios) if params.t_pred in horizons else None,
        "n_windows": [len(by_t[t]) for t in horizons],
        "n_groups": n_groups,
        "n_tracks": int(features["track_id"].astype(str).str.split("#", n=1).str[0].nunique()),
        "group_by": params.group_by,
        "folds": params.folds,
        "repeats": params.repeats,
        "study_mode": params.study_mode,
        "pooled_windows": len(extra[t_max]) if extra else 0,
    }


def choose_served(result: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The trajectory model to serve, from one view's study (the runtime view's audit folds).

    Rule (:data:`SERVED_RULE`): the LSTM only if, at ``t_pred``, its pooled ADE, its mean
    per-fold ADE and the mean over folds of its ADE ratio to constant velocity are all strictly
    below constant velocity's on the same test windows; otherwise constant velocity (also when
    ``t_pred`` is not among the studied horizons). The ratio weighs every fold alike, so a
    model that wins on the folds with large errors and loses on the typical one is not served.

    Returns:
        ``("lstm" | "cv", {"rule", "view", "t_pred", "ade": {model: pooled},
        "fold_mean_ade": {model: mean}, "ratio": pooled lstm/cv, "fold_ratio_mean": mean of the
        per-fold lstm/cv, "fold_wins": share of folds where the LSTM's ADE is lower})``.
    """
    t_pred, horizons = result["t_pred"], result["t_pred_study"]
    selection: dict[str, Any] = {"rule": SERVED_RULE, "view": result.get("view"), "t_pred": t_pred}
    if t_pred not in horizons:
        selection["reason"] = "t_pred is not a studied horizon: nothing to audit the LSTM on"
        return "cv", selection
    i = horizons.index(t_pred)
    pooled = {m: result["ade"][m][i] for m in MODELS}
    summaries = {m: result["per_fold"]["ade"][m][i] for m in MODELS}
    means = {m: summaries[m]["mean"] for m in MODELS}
    pairs = [
        (a, b)
        for a, b in zip(summaries["lstm"]["values"], summaries["cv"]["values"], strict=True)
        if a is not None and b is not None
    ]
    ratios = [a / b for a, b in pairs if b > 0]
    selection |= {
        "ade": pooled,
        "fold_mean_ade": means,
        "ratio": pooled["lstm"] / pooled["cv"] if pooled["cv"] > 0 else None,
        "fold_ratio_mean": float(np.mean(ratios)) if ratios else None,
        "fold_wins": float(np.mean([a < b for a, b in pairs])) if pairs else None,
    }
    better = (
        pooled["lstm"] < pooled["cv"]
        and means["lstm"] is not None
        and means["cv"] is not None
        and means["lstm"] < means["cv"]
        and bool(ratios)
        and selection["fold_ratio_mean"] < 1.0
    )
    return ("lstm" if better else "cv"), selection


def _split_errors(
    train: dict[int, Windows],
    test: dict[int, Windows],
    params: TrajectoryParams,
    fold_seed: int,
    fps: float,
    columns: tuple[str, ...],
) -> dict[int, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Per-window ADE/FDE of the LSTM and constant velocity on one fold's test windows.

    A module-level function of plain inputs so that :func:`prlp.parallel.map_folds` can run it
    in a worker. ``train`` holds the training windows of the horizons a network is trained
    for (:func:`_trained_horizons`); a horizon without its own network is scored on the cut
    largest one; horizons without a test window are left out.
    """
    t_max = max(test)
    sliced = None
    if params.study_mode == "slice":
        sliced = fit_windows(train[t_max], params, fold_seed, fps=fps, columns=columns)
    out: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for t, test_w in sorted(test.items()):
        if len(test_w) == 0:
            continue
        if sliced is None or (t in train and t != t_max):  # its own network (the served one)
            model = fit_windows(train[t], params, fold_seed, fps=fps, columns=columns)
            pred = model.predict_padded(test_w.history, test_w.lengths)
        else:
            pred = sliced.predict_padded(test_w.history, test_w.lengths)[:, :t]
        cv = ConstantVelocityPredictor(t, fps, columns).predict(test_w.histories())
        out[t] = {
            "lstm": displacement_errors(pred, test_w.future),
            "cv": displacement_errors(cv, test_w.future),
        }
    return out


def _trained_horizons(
    horizons: list[int], params: TrajectoryParams, chooses: bool = True
) -> list[int]:
    """Horizons a network is trained for in each fold.

    ``per_horizon``: every one. ``slice``: the largest (scored, cut, at every horizon) and,
    in the view that ``chooses`` the served model, ``t_pred``, whose network is trained as the
    served one is (on ``t_pred`` windows): that audit scores the served kind of network, not a
    cut longer one.
    """
    if params.study_mode != "slice":
        return horizons
    served = {params.t_pred} & set(horizons) if chooses else set()
    return sorted({horizons[-1]} | served)


def _select(windows: Windows, groups: set[str], *, train: bool) -> Windows:
    """Windows of groups outside (``train``) or inside (test) ``groups``."""
    labels = windows.groups.astype(str)
    inside = np.fromiter((g in groups for g in labels), dtype=bool, count=len(windows))
    return windows.take(np.flatnonzero(~inside if train else inside))


def _pooled(windows: Windows, extra: dict[int, Windows] | None, t: int) -> Windows:
    """Training windows plus the pooled datasets' windows of horizon ``t`` (if any)."""
    if not extra:
        return windows
    more = extra[t]
    return Windows(
        np.concatenate([windows.history, more.history]),
        np.concatenate([windows.lengths, more.lengths]),
        np.concatenate([windows.future, more.future]),
        np.concatenate([windows.groups.astype(object), more.groups.astype(object)]),
    )
