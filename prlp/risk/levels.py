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

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sklearn.preprocessing import StandardScaler

from prlp.config import ClusteringParams, NamingParams
from prlp.risk.clustering import CANDIDATES, METHODS, Method, cluster_means
from prlp.risk.definition import align_to, level_definition, read_definition
from prlp.risk.level_model import (
    Clusterer,
    embedding_options,
    make_clusterer,
    require_states,
)
from prlp.risk.naming import (
    STATE_COLUMNS,
    Alignment,
    check_names,
    name_clusters,
    name_levels,
    rule_text,
)
from prlp.risk.selection import (
    Candidate,
    Selection,
    SweepResult,
    cluster_silhouettes,
    select,
    silhouette,
    sweep,
)
from prlp.risk.stability import stability
from prlp.risk.symmetry import embed_states
from prlp.risk.tiered import TieredClusterer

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
    clusterers: dict[str, Clusterer]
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

        def curve(col: str) -> dict[str, dict[str, float | None]]:
            return {
                m: {str(int(r.k)): _json_number(r[col]) for _, r in g.iterrows()}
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
            # A method that collapsed to one cluster has no silhouette (NaN): null in JSON.
            "silhouette": _json_numbers(self.silhouettes["own"]),
            "silhouette_standardised": _json_numbers(self.silhouettes["standardised"]),
            "levels": level_centroids,
            "naming": _json_numbers(self.naming),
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


def _swept(method: str) -> Method:
    """The sweep method behind a pinned method (``tiered`` runs KPCA-KMC inside its tiers)."""
    return "kpca_kmc" if method == "tiered" else method  # type: ignore[return-value]


def _fit_candidates(
    states: np.ndarray,
    cols: list[int],
    params: ClusteringParams,
    k: int,
    seed: int,
    naming: NamingParams | None,
    z: np.ndarray,
) -> tuple[dict[str, Clusterer], dict[str, dict[str, Any]]]:
    """Fit every candidate method at K and judge it: naming verdict, silhouette, smallest share.

    Returns:
        The fitted candidates and, per method, ``{naming_ok, missing, silhouette, min_share}``
        (or ``{error}`` when the method cannot fit these states, e.g. a TTC tier too small).
    """
    fitted: dict[str, Clusterer] = {}
    report: dict[str, dict[str, Any]] = {}
    for method in CANDIDATES:
        try:
            model = make_clusterer(params, k, method, seed, cols).fit(states[:, cols])
        except ValueError as exc:
            report[method] = {"error": str(exc), "naming_ok": False}
            continue
        verdict = name_clusters(cluster_means(states, model.labels_, k, empty=np.nan), naming)
        fitted[method] = model
        report[method] = {
            "naming_ok": verdict.ok,
            "missing": verdict.missing,
            "silhouette": silhouette(z, model.labels_, params.silhouette_sample, seed),
            "min_share": float(np.bincount(model.labels_, minlength=k).min() / len(z)),
        }
        if isinstance(model, TieredClusterer):
            report[method]["ttc_split_s"] = model.threshold_
    return fitted, report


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

    Both sweep methods run when ``params.method`` is ``auto``; a pinned method is swept alone
    (``tiered`` pinned: the KPCA-KMC sweep gives the K curves). With ``auto`` every candidate
    (``kpca_kmc``, ``sc``, ``tiered``) is fitted at the chosen K and judged (naming verdict,
    standardised silhouette, smallest share; ``naming.candidates`` of the description), and the
    method rule of :func:`prlp.risk.selection.choose_method` picks the one whose S_all clusters
    are used. S_p and S_v have no TTC column: with ``tiered`` they are KPCA-KMC. The S_all
    levels are named by the guarded rule of :mod:`prlp.risk.naming` (or aligned to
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
        methods=METHODS if params.method == "auto" else (_swept(params.method),),
        n_neighbors=params.sc_neighbors,
        silhouette_sample=params.silhouette_sample,
        random_state=seed,
        **embedding_options(params),
    )
    selection = select(result, params.k, params.method, params.min_cluster_share)
    k = selection.k
    z = StandardScaler().fit_transform(states[:, cols])
    fitted: dict[str, Clusterer] = {}
    candidates: dict[str, dict[str, Any]] = {}
    if params.method == "auto":
        fitted, candidates = _fit_candidates(states, cols, params, k, seed, naming, z)
        selection = select(
            result, params.k, "auto", params.min_cluster_share,
            {m: Candidate(c["silhouette"], c["min_share"], c["missing"])
             for m, c in candidates.items() if "error" not in c},
        )  # fmt: skip
    clusterers: dict[str, Clusterer] = {}
    names: dict[str, list[str]] = {}
    centroids: dict[str, np.ndarray] = {}
    labels = features[["track_id", "frame"]].copy().reset_index(drop=True)
    for key, columns in FEATURE_SETS.items():
        idx = cols if key == "all" else [STATE_COLUMNS.index(c) for c in columns]
        clusterer = fitted.get(selection.method) if key == "all" else None
        if clusterer is None:
            clusterer = make_clusterer(params, k, selection.method, seed, idx).fit(states[:, idx])
        clusterer.feature_names_ = [STATE_COLUMNS[i] for i in idx]
        means = cluster_means(states, clusterer.labels_, k, empty=np.nan)
        clusterers[key], centroids[key] = clusterer, means
        names[key] = name_levels(means, naming)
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
        "candidates": candidates,
    }
    labels["level"] = np.asarray(names["all"], dtype=object)[labels["cluster"].to_numpy()]
    labels["level_ttc"] = np.asarray(names["ttc"], dtype=object)[labels["cluster_ttc"].to_numpy()]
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
    if "tiered" in fitted:  # its own space is the standardised state (each tier embeds apart)
        sil_own["tiered"] = sil_std["tiered"] = float(candidates["tiered"]["silhouette"])
        per_point["tiered"] = cluster_silhouettes(
            z, fitted["tiered"].labels_, params.silhouette_sample, seed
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


def _json_number(value: Any) -> float | None:
    """A float for JSON: NaN or infinite (no value, e.g. a degenerate partition) → None."""
    number = float(value)
    return number if np.isfinite(number) else None


def _json_numbers(content: Any) -> Any:
    """``content`` with every non-finite float replaced by None (nested dicts and lists)."""
    if isinstance(content, dict):
        return {k: _json_numbers(v) for k, v in content.items()}
    if isinstance(content, list | tuple):
        return [_json_numbers(v) for v in content]
    if isinstance(content, float) and not np.isfinite(content):
        return None
    return content
