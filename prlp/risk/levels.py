"""Risk levels of a features table: sweep, select, cluster S_all/S_p/S_v/S_TTC, name, align.

:func:`discover_levels` is what ``prlp risk cluster`` runs. Its output, :class:`LevelDiscovery`,
holds the per-state labels (``level`` from S_all, ``level_ttc`` from S_TTC, the ground truth of
Φ_all and Φ_ttc), the sweep table (Figs. 8–9), the per-feature-set clusterings (Fig. 10) and a
JSON-able description (``clusters.json`` / ``metrics/clustering.json``).

**State embedding**: with ``risk.clustering.mirror_symmetric`` every state is first mapped to its
mirror-canonical form (:mod:`prlp.risk.symmetry`: ``y → |y|``, ``vy → sign(y)·vy``), so the
clusterings, the centroids (and hence the names and the alignment), the stability resamples and
:class:`LevelModel` all live in that frame; the level definition records the flag
(``mirror_symmetric``) so every later fit and the classifiers embed states the same way.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sklearn.metrics import adjusted_rand_score

from prlp.config import ClusteringParams, NamingParams
from prlp.errors import InputError, located
from prlp.risk.clustering import (
    METHODS,
    RiskClusterer,
    Selection,
    SweepResult,
    cluster_silhouettes,
    select,
    sweep,
)
from prlp.risk.naming import (
    STATE_COLUMNS,
    Alignment,
    align,
    check_names,
    name_levels,
    rule_text,
)
from prlp.risk.symmetry import embed_states

DEFINITION_FORMAT = "prlp.levels/1"
"""Format tag of a reference level definition (:func:`level_definition`)."""

FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "all": STATE_COLUMNS,
    "p": ("x", "y"),
    "v": ("vx", "vy"),
    "ttc": ("ttc",),
}
"""The paper's feature sets (eqs. 21–24)."""


@dataclass
class LevelDiscovery:
    """Everything ``prlp risk cluster`` learns from one dataset."""

    labels: pd.DataFrame
    sweep: SweepResult
    selection: Selection
    clusterers: dict[str, RiskClusterer]
    names: dict[str, list[str]]
    centroids: dict[str, np.ndarray]
    silhouettes: dict[str, dict[str, float]]
    per_point_silhouettes: dict[str, tuple[np.ndarray, np.ndarray]]
    alignment: Alignment | None = None
    naming: dict[str, Any] = field(default_factory=dict)
    stability: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    mirror_symmetric: bool = False

    def definition(self, dataset: str | None = None) -> dict[str, Any]:
        """The versioned reference definition of the S_all levels (:func:`level_definition`)."""
        return level_definition(
            self.clusterers["all"],
            self.centroids["all"],
            self.names["all"],
            self.selection.method,
            self.naming.get("rule", ""),
            dataset,
            mirror_symmetric=self.mirror_symmetric,
        )

    def describe(self) -> dict[str, Any]:
        """The JSON description: K, method, AIC/BIC, silhouettes, level centroids, naming."""
        table = self.sweep.table
        sel = self.selection

        def curve(col: str) -> dict[str, dict[str, float]]:
            return {
                m: {str(int(r.k)): float(r[col]) for _, r in g.iterrows()}
                for m, g in table.groupby("method")
            }

        level_centroids: dict[str, dict[str, Any]] = {}
        for cluster, name in enumerate(self.names["all"]):
            entry = dict(
                zip(STATE_COLUMNS, map(float, self.centroids["all"][cluster]), strict=True)
            )
            entry["cluster"] = cluster
            entry["share"] = float((self.labels["cluster"] == cluster).mean())
            key = name if name not in level_centroids else f"{name} #{cluster}"
            level_centroids[key] = entry
        out = {
            "k": sel.k,
            "k_rule": sel.k_rule,
            "k_reason": sel.k_reason,
            "method": sel.method,
            "method_reason": sel.method_reason,
            "mirror_symmetric": self.mirror_symmetric,
            "state_frame": STATE_FRAMES[self.mirror_symmetric],
            "n_states": len(self.labels),
            "approximate": bool(self.sweep.approximate),
            "aic": curve("aic"),
            "bic": curve("bic"),
            "aic_paper": curve("aic_paper"),
            "bic_paper": curve("bic_paper"),
            "silhouette": self.silhouettes["own"],
            "silhouette_standardised": self.silhouettes["standardised"],
            "levels": level_centroids,
            "naming": self.naming,
            "stability": self.stability,
            "cluster_names": {k: v for k, v in self.names.items()},
            "centroids": {k: v.tolist() for k, v in self.centroids.items()},
            "scale": self.clusterers["all"].scaler_.scale_.tolist(),
        }
        if self.alignment is not None:
            out["alignment"] = {
                "mapping": {str(k): v for k, v in self.alignment.mapping.items()},
                "shift": {str(k): v for k, v in self.alignment.shift.items()},
                "mean_shift": self.alignment.mean_shift,
            }
        return out


STATE_FRAMES: dict[bool, str] = {
    False: "raw: x forward, y left (m), vx, vy relative velocity (m/s), ttc (s)",
    True: "mirror-canonical: y = |y| (lateral offset, m), vy = lateral velocity away from the "
    "path (+) or toward it (-), x, vx, ttc as measured",
}
"""The frame of the centroids in ``clusters.json``, in words, by ``mirror_symmetric``."""


def level_definition(
    clusterer: RiskClusterer,
    centroids: np.ndarray,
    names: list[str],
    method: str,
    rule: str,
    dataset: str | None = None,
    *,
    mirror_symmetric: bool = False,
) -> dict[str, Any]:
    """A versioned, JSON-able reference level definition.

    ``version`` is a content hash (sha256 of the centroids, names and scaler), so two definitions
    with the same levels carry the same version and a re-clustering aligned to it can say which
    definition it follows.

    Args:
        clusterer: The fitted S_all clusterer (for its scaler).
        centroids: (K, 5) member means of ``x, y, vx, vy, ttc``.
        names: Level name of every cluster.
        method: Clustering method.
        rule: The naming rule in words.
        dataset: Dataset the levels were learned on.
        mirror_symmetric: The states (and centroids) are mirror-canonical
            (:mod:`prlp.risk.symmetry`).

    Returns:
        ``{"format", "version", "dataset", "features", "state_columns", "mirror_symmetric",
        "k", "method", "centroids", "names", "scaler": {"mean", "scale"}, "rule"}``.
    """
    core: dict[str, Any] = {
        "state_columns": list(STATE_COLUMNS),
        "features": list(getattr(clusterer, "feature_names_", STATE_COLUMNS)),
        "k": len(names),
        "method": method,
        "centroids": np.round(np.asarray(centroids, dtype=float), 9).tolist(),
        "names": list(names),
        "scaler": {
            "mean": np.round(clusterer.scaler_.mean_, 9).tolist(),
            "scale": np.round(clusterer.scaler_.scale_, 9).tolist(),
        },
    }
    if mirror_symmetric:  # hashed only when set: raw definitions keep their earlier versions
        core["mirror_symmetric"] = True
    digest = hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]
    return {
        "format": DEFINITION_FORMAT,
        "version": digest,
        "dataset": dataset,
        **core,
        "mirror_symmetric": bool(mirror_symmetric),
        "rule": rule,
    }


def read_definition(content: dict[str, Any], source: str | Path | None = None) -> dict[str, Any]:
    """The reference level definition inside a ``clusters.json`` or a definition file.

    Args:
        content: Parsed JSON: a definition (``format`` = :data:`DEFINITION_FORMAT`) or a
            ``clusters.json`` holding one under ``definition`` (older files: built from their
            ``centroids``/``cluster_names``/``scale``).
        source: File name for error messages.

    Raises:
        InputError: Neither form.
    """
    if content.get("format") == DEFINITION_FORMAT:
        return content
    if isinstance(content.get("definition"), dict):
        return content["definition"]
    try:
        return {
            "format": DEFINITION_FORMAT,
            "version": None,
            "k": len(content["cluster_names"]["all"]),
            "method": content.get("method"),
            "centroids": content["centroids"]["all"],
            "names": content["cluster_names"]["all"],
            "scaler": {"mean": None, "scale": content["scale"]},
        }
    except (KeyError, TypeError) as exc:
        raise InputError(located(source, "not a level definition or clusters.json")) from exc


def _clusterer(params: ClusteringParams, k: int, method: str, seed: int) -> RiskClusterer:
    return RiskClusterer(
        n_clusters=k,
        method=method,  # type: ignore[arg-type]
        gamma=params.kpca_gamma,
        n_components=params.kpca_components,
        n_neighbors=params.sc_neighbors,
        exact_max_states=params.exact_max_states,
        nystrom_components=params.nystrom_components,
        random_state=seed,
    )


def require_states(
    n_states: int, k: int, min_per_cluster: int, source: str | Path | None, what: str = "states"
) -> None:
    """Refuse too few states for K clusters: at least ``k * min_per_cluster``.

    Raises:
        InputError: One line naming ``source``.
    """
    need = k * min_per_cluster
    if n_states < need:
        raise InputError(
            located(
                source,
                f"only {n_states} {what}; need at least {need} ({min_per_cluster} per cluster "
                f"for up to {k} clusters, risk.min_states_per_cluster)",
            )
        )


@dataclass
class LevelModel:
    """A fitted level definition that labels states out of sample.

    Attributes:
        clusterer: Fitted clusterer of the S_all (or S_TTC) columns.
        columns: Indices into ``STATE_COLUMNS`` the clusterer reads.
        names: Level name of every cluster.
        centroids: (K, 5) member means (mirror-canonical when ``mirror``).
        missing: Levels whose guard no named cluster satisfies.
        mirror: States are embedded mirror-canonically before clustering.
    """

    clusterer: RiskClusterer
    columns: list[int]
    names: list[str]
    centroids: np.ndarray
    missing: list[str]
    mirror: bool = False

    def clusters(self, states: np.ndarray) -> np.ndarray:
        """Cluster of raw states (n, 5) in ``STATE_COLUMNS`` order (out of sample)."""
        embedded = embed_states(states, STATE_COLUMNS, self.mirror)
        return self.clusterer.predict(embedded[:, self.columns])

    def predict(self, states: np.ndarray) -> np.ndarray:
        """Level names of raw states (n, 5) in ``STATE_COLUMNS`` order."""
        return np.asarray(self.names, dtype=object)[self.clusters(states)]


def fit_level_model(
    states: np.ndarray,
    params: ClusteringParams,
    k: int,
    method: str,
    seed: int,
    naming: NamingParams | None = None,
    reference: dict[str, Any] | None = None,
    columns: list[int] | None = None,
    mirror: bool | None = None,
) -> LevelModel:
    """Cluster states (e.g. the training folds only) and name them, aligned to a reference.

    Args:
        states: (n, 5) raw states in ``STATE_COLUMNS`` order.
        params: ``risk.clustering``.
        k: Number of clusters.
        method: Clustering method.
        seed: Seed.
        naming: Naming thresholds.
        reference: A level definition (:func:`read_definition`) to align to; None = rule names.
        columns: Columns clustered (default: ``params.features``).
        mirror: Embed states mirror-canonically (None = ``params.mirror_symmetric``).

    Returns:
        The fitted level model.
    """
    mirror = params.mirror_symmetric if mirror is None else bool(mirror)
    embedded = embed_states(states, STATE_COLUMNS, mirror)
    cols = columns if columns is not None else [STATE_COLUMNS.index(c) for c in params.features]
    clusterer = _clusterer(params, k, method, seed).fit(embedded[:, cols])
    means = _means(embedded, clusterer.labels_, k)
    if reference is not None and len(cols) == len(STATE_COLUMNS):
        names = align_to(means, reference, mirror, naming).names
    else:
        names = name_levels(means, naming)
    return LevelModel(clusterer, cols, names, means, check_names(means, names, naming), mirror)


def align_to(
    centroids: np.ndarray,
    reference: dict[str, Any],
    mirror: bool,
    naming: NamingParams | None = None,
) -> Alignment:
    """Align centroids to a reference level definition in a common state frame.

    Both sides are compared in the mirror-canonical frame when either is mirror-canonical
    (centroids of a raw clustering mapped to their left-side image), else raw; the names are the
    reference's (:func:`prlp.risk.naming.align`).

    Args:
        centroids: (K, 5) new centroids (mirror-canonical when ``mirror``).
        reference: A level definition (:func:`read_definition`).
        mirror: The new centroids are mirror-canonical.
        naming: Naming thresholds for unmatched clusters.
    """
    ref = np.asarray(reference["centroids"], dtype=float)
    new = np.asarray(centroids, dtype=float)
    if mirror or bool(reference.get("mirror_symmetric", False)):
        ref = embed_states(ref, STATE_COLUMNS, True)
        new = embed_states(new, STATE_COLUMNS, True)
    scale = reference.get("scaler", {}).get("scale")
    usable = scale is not None and len(scale) == ref.shape[1]
    std = np.asarray(scale, dtype=float) if usable else None
    return align(new, ref, list(reference["names"]), std, naming)


def _means(states: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((k, states.shape[1]))
    for c in range(k):
        members = states[labels == c]
        out[c] = members.mean(axis=0) if len(members) else np.nan
    return out


def stability(
    states: np.ndarray,
    groups: np.ndarray,
    reference_labels: np.ndarray,
    reference_names: list[str],
    params: ClusteringParams,
    k: int,
    method: str,
    seed: int,
    naming: NamingParams | None = None,
) -> dict[str, Any]:
    """Cluster stability over bootstrap resamples of scenes.

    Each resample draws the scenes (groups) with replacement, refits the clustering on their
    states, labels *every* state out of sample and compares with the full-data partition: the
    adjusted Rand index (label-permutation free) and the share of states that keep their level
    after aligning the resample's levels to the full-data ones (Hungarian on centroids).

    Args:
        states: (n, 5) states, already embedded (mirror-canonical when
            ``params.mirror_symmetric``; the map is idempotent).
        groups: Scene group of every state.
        reference_labels: Full-data cluster of every state.
        reference_names: Full-data level name of every cluster.
        params: ``risk.clustering`` (``stability_resamples`` resamples).
        k: Number of clusters.
        method: Clustering method.
        seed: Seed of the resampling.
        naming: Naming thresholds.

    Returns:
        ``{"resamples", "groups", "ari": summary, "level_agreement": summary}`` (summaries as
        :func:`prlp.protocol.fold_summary`); ``{"resamples": 0}`` when skipped.
    """
    from prlp.protocol import fold_summary

    n = params.stability_resamples
    unique = np.unique(np.asarray(groups).astype(str))
    if n == 0 or len(unique) < 2:
        return {"resamples": 0, "groups": len(unique), "reason": "fewer than 2 scenes or off"}
    labels_str = np.asarray(groups).astype(str)
    rows_of = {g: np.flatnonzero(labels_str == g) for g in unique}
    ref_means = _means(states, reference_labels, k)
    scale = states.std(axis=0) + 1e-9
    ref_level = np.asarray(reference_names, dtype=object)[reference_labels]
    rng = np.random.default_rng(seed)
    aris, agree = [], []
    for b in range(n):
        pick = rng.choice(unique, size=len(unique), replace=True)
        rows = np.concatenate([rows_of[g] for g in pick])
        if len(rows) <= k:
            continue
        model = fit_level_model(
            states[rows], params, k, method, seed + b, naming,
            {"centroids": ref_means, "names": reference_names, "scaler": {"scale": scale},
             "mirror_symmetric": params.mirror_symmetric},
        )  # fmt: skip
        cluster = model.clusters(states)
        aris.append(float(adjusted_rand_score(reference_labels, cluster)))
        agree.append(float(np.mean(np.asarray(model.names, dtype=object)[cluster] == ref_level)))
    return {
        "resamples": len(aris),
        "groups": len(unique),
        "ari": fold_summary(aris),
        "level_agreement": fold_summary(agree),
    }


def discover_levels(
    features: pd.DataFrame,
    params: ClusteringParams,
    seed: int,
    reference: dict[str, Any] | None = None,
    naming: NamingParams | None = None,
    *,
    min_per_cluster: int = 1,
    group_by: str = "scene",
    source: str | Path | None = None,
) -> LevelDiscovery:
    """Sweep K, select K and method, cluster each feature set, name the levels.

    Both methods are swept when ``params.method`` is ``auto``; a pinned method is swept alone.
    The S_all levels are named by the guarded rule of :mod:`prlp.risk.naming` (or aligned to
    ``reference``); ``naming`` in the description says whether every level's guard holds, and
    ``stability`` reports the bootstrap ARI over scenes.

    Args:
        features: Features table.
        params: ``risk.clustering`` parameters.
        seed: Random seed.
        reference: A previous ``clusters.json`` description or level definition (the
            champion's); when given, the S_all clusters take its names by Hungarian alignment
            of centroids.
        naming: ``risk.naming`` thresholds (None = defaults).
        min_per_cluster: Refuse fewer than ``k_max * min_per_cluster`` states.
        group_by: Groups of the stability bootstrap (``scene`` or ``track``).
        source: File name for error messages.

    Returns:
        The discovery.

    Raises:
        InputError: Too few states.
    """
    states = embed_states(
        features[list(STATE_COLUMNS)].to_numpy(dtype=float), STATE_COLUMNS, params.mirror_symmetric
    )
    require_states(len(states), max(params.k_max, params.k or 0), min_per_cluster, source)
    cols = [STATE_COLUMNS.index(c) for c in params.features]
    result = sweep(
        states[:, cols],
        range(params.k_min, params.k_max + 1),
        methods=METHODS if params.method == "auto" else (params.method,),
        gamma=params.kpca_gamma,
        n_components=params.kpca_components,
        n_neighbors=params.sc_neighbors,
        exact_max_states=params.exact_max_states,
        nystrom_components=params.nystrom_components,
        silhouette_sample=params.silhouette_sample,
        random_state=seed,
    )
    selection = select(result, params.k, params.method, params.min_cluster_share)
    k = selection.k
    clusterers: dict[str, RiskClusterer] = {}
    names: dict[str, list[str]] = {}
    centroids: dict[str, np.ndarray] = {}
    labels = features[["track_id", "frame"]].copy().reset_index(drop=True)
    for key, columns in FEATURE_SETS.items():
        idx = cols if key == "all" else [STATE_COLUMNS.index(c) for c in columns]
        clusterer = _clusterer(params, k, selection.method, seed).fit(states[:, idx])
        clusterer.feature_names_ = [STATE_COLUMNS[i] for i in idx]
        member_means = _means(states, clusterer.labels_, k)
        clusterers[key], centroids[key] = clusterer, member_means
        names[key] = name_levels(member_means, naming)
        labels[f"cluster_{key}" if key != "all" else "cluster"] = clusterer.labels_
    alignment = None
    if reference is not None:
        ref = dict(read_definition(reference))
        if len(cols) != len(STATE_COLUMNS):
            ref["scaler"] = {}
        alignment = align_to(centroids["all"], ref, params.mirror_symmetric, naming)
        names["all"] = alignment.names
    missing = check_names(centroids["all"], names["all"], naming)
    naming_block = {
        "ok": not missing,
        "missing": missing,
        "rule": rule_text(naming if naming is not None else NamingParams()),
        "aligned_to": None if reference is None else read_definition(reference).get("version"),
    }
    labels["level"] = np.asarray(names["all"], dtype=object)[labels["cluster"].to_numpy()]
    labels["level_ttc"] = np.asarray(names["ttc"], dtype=object)[labels["cluster_ttc"].to_numpy()]
    z = clusterers["all"].scaler_.transform(states[:, cols])
    sil_own, sil_std, per_point = {}, {}, {}
    for method in ("kpca_kmc", "sc"):
        row = result.table[(result.table.method == method) & (result.table.k == k)]
        if row.empty:
            continue
        sil_own[method] = float(row.silhouette.iloc[0])
        sil_std[method] = float(row.silhouette_std.iloc[0])
        per_point[method] = cluster_silhouettes(
            z, result.labels[(method, k)], params.silhouette_sample, seed
        )
    stable: dict[str, Any] = {"resamples": 0}
    if params.stability_resamples > 0 and "scene" in features.columns:
        from prlp.protocol import scene_groups

        stable = stability(
            states, scene_groups(features, group_by), labels["cluster"].to_numpy(),
            names["all"], params, k, selection.method, seed, naming,
        )  # fmt: skip
        stable["group_by"] = group_by
    return LevelDiscovery(
        labels=labels,
        sweep=result,
        selection=selection,
        clusterers=clusterers,
        names=names,
        centroids=centroids,
        silhouettes={"own": sil_own, "standardised": sil_std},
        per_point_silhouettes=per_point,
        alignment=alignment,
        naming=naming_block,
        stability=stable,
        mirror_symmetric=params.mirror_symmetric,
    )
