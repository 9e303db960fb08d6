"""End-to-end evaluation of future risk-level sequences (paper section 3.4, Fig. 14).

**Protocol** (:mod:`prlp.protocol`, shared with the ADE study, the SVM CV and the gate): folds
grouped by ``risk.group_by`` (default ``scene``: KITTI sequence, VCI clip × ego vehicle, a bag),
``risk.folds`` folds repeated ``risk.repeats`` times with reshuffled groups. In every fold, on the
training folds only:

1. the level definition is refitted (the clustering of ``clusters.json``: same K, method and
   state embedding, raw or mirror-canonical (:mod:`prlp.risk.symmetry`),
   aligned by Hungarian matching to its reference definition, so level names mean the same in
   every fold); the test states are labelled *out of sample* (the level of the nearest training
   state, :class:`prlp.risk.level_model.LevelModel`), never clustered with the training states;
2. Φ_all is fitted on the training states and their levels, and its warning operating point
   (:mod:`prlp.risk.operating_point`) chosen on constant-velocity predictions of the training
   tracks (``risk.operating_point``); Φ_ttc on TTC alone against its own
   TTC-only clustering (also refitted per fold), and it is scored against those TTC-only labels;
3. the trajectory model (LSTM via :func:`prlp.trajectory.fit_lstm`, or constant velocity) is
   fitted in each view.

**Views**: ``runtime`` (the gate's): model inputs and the current state from the causal columns
(:mod:`prlp.history`); ``paper``: the whole-track LOWESS. The truth (levels of the true future
states) is always the whole-track state labelled by the fold's level definition.

**Reported**, per view, for the model and two baselines on the same (origin, horizon) pairs —
``cv`` (constant-velocity trajectories through the same Φ_all) and ``persistence`` (the level of
the current observed state, classified by Φ_all, repeated for every horizon):
accuracy, balanced accuracy, macro-F1, confusion matrix (rows = true, columns = predicted, in
:data:`prlp.LEVELS` order), per-level miss rate (``error``: share of a true level predicted as
another, the paper's target-class error), level-change accuracy (true level at ``t + k`` differs
from the level at ``t``) pooled and per horizon with bootstrap confidence intervals over scenes
(and the paired model − cv difference), recall of transitions into Dangerous and Alert, the
warning lead time of Dangerous onsets, the Dangerous and Alert miss rates per horizon
(``error_per_horizon``) beside those of the current observed state classified with no
prediction at all (``now``, horizon 0: what the state estimate alone costs), and per-fold values
with mean and spread.
The pairs and the metrics pooled from them are in :mod:`prlp.risk.pairs`; the scores
themselves, and the definition of the warning lead time, in :mod:`prlp.risk.scores`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from prlp.config import Params
from prlp.errors import InputError, located
from prlp.parallel import map_folds
from prlp.risk.naming import STATE_COLUMNS
from prlp.risk.operating_point import OperatingPoint, calibrate, summarise_points
from prlp.risk.pairs import ViewPairs, collect_pairs, pooled_metrics
from prlp.risk.training import fit_classifier

VIEWS = ("runtime", "paper")
FAR_SD = 1.0
"""A test state farther than this (standardised units) from every training state is *far*."""


def _predictor(model: Any, phi: Any, phi_ttc: Any, params: Params, view: str) -> Any:
    from prlp.predictor import RiskPredictor

    tp = params.trajectory
    common: dict[str, Any] = {
        "min_obs": tp.min_obs,
        "max_obs": tp.max_obs,
        "ttc_cap_s": params.features.ttc_cap_s,
        "features": params.features,
    }
    try:
        return RiskPredictor(model, phi, phi_ttc, view=view, **common)
    except TypeError:  # a predictor without views (whole-track inputs only)
        if view != "paper":
            raise
        return RiskPredictor(model, phi, phi_ttc, **common)


def evaluate_risk(
    features: pd.DataFrame,
    definition: dict[str, Any],
    params: Params,
    kernel: str,
    kernel_ttc: str | None = None,
    trajectory: str = "lstm",
    views: tuple[str, ...] = VIEWS,
    progress: Callable[[str], None] | None = None,
    source: str | Path | None = None,
    jobs: int = 1,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """Scene-grouped, repeated k-fold evaluation of the composed predictor and its baselines.

    Args:
        features: Features table (whole-track and causal columns).
        definition: The reference level definition (:func:`prlp.risk.definition.read_definition`
            of ``clusters.json``): K, method, centroids and names every fold is aligned to.
        params: All parameters (``trajectory``, ``risk``, ``features.ttc_cap_s``, ``seed``).
        kernel: Kernel of Φ_all (the classifier study's best).
        kernel_ttc: Kernel of Φ_ttc (None = skip Φ_ttc).
        trajectory: ``lstm`` (fitted per fold and view) or ``cv``.
        views: Views to evaluate; the first is the top-level one (``runtime``), the others go
            under ``views``.
        progress: Called with a message at each fold.
        source: File name for error messages.
        jobs: Worker processes for the folds (:func:`prlp.parallel.map_folds`); the metrics
            do not depend on it.

    Returns:
        The metrics (DESIGN.md ``risk.json`` entry of the first view plus ``views``) and the
        Fig. 13 timeline of one track of the first view.

    Raises:
        InputError: Fewer scenes than folds, too few states, or a fold with one level.
    """
    from prlp.protocol import grouped_folds, scene_groups
    from prlp.risk.level_model import require_states

    seed, rp = params.seed, params.risk
    k_levels = int(definition["k"])
    require_states(len(features), k_levels, rp.min_states_per_cluster * rp.folds, source)
    data = features.reset_index(drop=True).copy()
    data["_group"] = scene_groups(data, rp.group_by)
    n_groups = data["_group"].nunique()
    if n_groups < rp.folds:
        raise InputError(
            located(
                source,
                f"only {n_groups} {rp.group_by}(s) for {rp.folds} folds (risk.folds, "
                f"risk.group_by); need at least as many {rp.group_by}s as folds",
            )
        )
    folds = list(grouped_folds(data["_group"].to_numpy(), rp.folds, rp.repeats, seed))
    setting = _FoldSetting(definition, params, kernel, kernel_ttc, trajectory, views, source)
    tasks = [(data, f.train, f.test, i, setting) for i, f in enumerate(folds)]

    def done(i: int) -> None:
        if progress:
            progress(
                f"repeat {folds[i].repeat + 1}/{rp.repeats} fold {folds[i].fold + 1}/{rp.folds}"
            )

    pairs = {view: ViewPairs() for view in views}
    fold_missing: list[list[str]] = []
    points: list[OperatingPoint | None] = []
    far = (0, 0)
    fps = None
    for result in map_folds(_evaluate_fold, tasks, jobs, done):
        fold_missing.append(result.missing)  # combined in fold order: same metrics for any jobs
        far = (far[0] + result.far[0], far[1] + result.far[1])
        points.append(result.operating_point)
        fps = result.fps if result.fps is not None else fps
        for view, fold_pairs in result.pairs.items():
            pairs[view].merge(fold_pairs)
    out: dict[str, Any] = {}
    timeline = pd.DataFrame()
    for i, view in enumerate(views):
        block = pooled_metrics(pairs[view], rp.bootstrap, seed, fps or 1.0)
        block.update({"trajectory": trajectory, "kernel": kernel, "kernel_ttc": kernel_ttc})
        block["operating_point"] = summarise_points(points)
        block["protocol"] = {
            "group_by": rp.group_by,
            "folds": rp.folds,
            "repeats": rp.repeats,
            "groups": int(n_groups),
            "bootstrap": rp.bootstrap,
            "levels": "refitted on the training folds, aligned to the reference definition, "
            "test states labelled out of sample (level of the nearest training state)",
            "definition_version": definition.get("version"),
            "folds_with_missing_levels": sum(bool(m) for m in fold_missing),
            "missing_levels_per_fold": fold_missing,
            "far_test_share": far[0] / far[1] if far[1] else None,
            "far_test_meaning": f"share of test states more than {FAR_SD:g} standardised units "
            "from every training state of their fold: where the level definition extrapolates",
        }
        if i == 0:
            out.update(block)
            out["view"] = view
            timeline = pairs[view].timeline if pairs[view].timeline is not None else timeline
        else:
            out.setdefault("views", {})[view] = block
    return out, timeline


@dataclass(frozen=True)
class _FoldSetting:
    """What every fold of :func:`evaluate_risk` shares (pickled once per task)."""

    definition: dict[str, Any]
    params: Params
    kernel: str
    kernel_ttc: str | None
    trajectory: str
    views: tuple[str, ...]
    source: str | Path | None


@dataclass
class _FoldResult:
    missing: list[str]
    fps: float | None
    pairs: dict[str, ViewPairs]
    far: tuple[int, int] = (0, 0)  # test states beyond FAR_SD of every training state, of all
    operating_point: OperatingPoint | None = None  # Φ_all's, chosen on the training tracks


def _evaluate_fold(
    data: pd.DataFrame, train_rows: np.ndarray, test_rows: np.ndarray, fold_no: int,
    setting: _FoldSetting,
) -> _FoldResult:  # fmt: skip
    """Steps 1-3 of the module docstring on one fold; the (origin, horizon) pairs per view.

    A module-level function of plain inputs so that :func:`prlp.parallel.map_folds` can run it
    in a worker.
    """
    from prlp.risk.level_model import fit_level_model
    from prlp.trajectory import ConstantVelocityPredictor

    definition, params, source = setting.definition, setting.params, setting.source
    seed, tp, rp = params.seed, params.trajectory, params.risk
    k_levels, method = int(definition["k"]), str(definition.get("method") or "kpca_kmc")
    mirror = bool(definition.get("mirror_symmetric", False))  # the definition's state embedding
    states = data[list(STATE_COLUMNS)].to_numpy(dtype=float)
    levels = fit_level_model(
        states[train_rows], rp.clustering, k_levels, method, seed, rp.naming, definition,
        mirror=mirror,
    )  # fmt: skip
    levels_ttc = fit_level_model(
        states[train_rows], rp.clustering, k_levels, method, seed, rp.naming, columns=[4],
        mirror=mirror,
    )  # fmt: skip
    truth = levels.predict(states)
    truth_ttc = levels_ttc.predict(states)
    train_levels = truth[train_rows].astype(str)
    if len(np.unique(train_levels)) < 2:
        raise InputError(located(source, "a training fold has only one risk level"))
    phi = fit_classifier(
        states[train_rows], train_levels, setting.kernel, rp.classifier, seed, STATE_COLUMNS,
        mirror=mirror,
    )  # fmt: skip
    train = data.iloc[train_rows]
    if rp.operating_point.enabled:  # chosen on the training tracks only
        phi.set_operating_point(calibrate(phi, train, train_levels, params))
    phi_ttc = None
    if setting.kernel_ttc is not None and len(np.unique(truth_ttc[train_rows])) > 1:
        phi_ttc = fit_classifier(
            states[train_rows][:, 4:5], truth_ttc[train_rows].astype(str), setting.kernel_ttc,
            rp.classifier, seed, ("ttc",),
        )  # fmt: skip
    test = data.iloc[test_rows].copy()
    test["_level"] = truth[test_rows].astype(str)
    test["_level_ttc"] = truth_ttc[test_rows].astype(str)
    distance = levels.nearest_distance(states[test_rows])
    far = (int(np.sum(distance > FAR_SD)), len(test_rows))
    out = _FoldResult(levels.missing, None, {}, far, phi.operating_point)
    for view in setting.views:
        if setting.trajectory == "lstm":
            from prlp.trajectory import fit_lstm

            model: Any = fit_lstm(train, tp, seed, view=view)
        else:
            from prlp.history import infer_fps

            model = ConstantVelocityPredictor(t_pred=tp.t_pred, fps=infer_fps(data))
        out.fps = float(model.fps)
        cv_model = ConstantVelocityPredictor(
            t_pred=tp.t_pred, fps=model.fps, input_columns=tuple(model.input_columns)
        )
        sp = _predictor(model, phi, phi_ttc, params, view).predict_states(test)
        sp_cv = _predictor(cv_model, phi, None, params, view).predict_states(test)
        if len(sp.origin) == 0:
            continue
        out.pairs[view] = ViewPairs()
        collect_pairs(out.pairs[view], sp, sp_cv, phi, view, fold_no)
    return out
