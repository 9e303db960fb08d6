"""Risk levels of a features table: sweep, select, cluster S_all/S_p/S_v/S_TTC, name, align.

:func:`discover_levels` is what ``prlp risk cluster`` runs. Its output, :class:`LevelDiscovery`,
holds the per-state labels (``level`` from S_all, ``level_ttc`` from S_TTC, the ground truth of
Φ_all and Φ_ttc), the sweep table (Figs. 8–9), the per-feature-set clusterings (Fig. 10) and a
JSON-able description (``clusters.json`` / ``metrics/clustering.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from prlp.config import ClusteringParams
from prlp.risk.clustering import (
    METHODS,
    RiskClusterer,
    Selection,
    SweepResult,
    cluster_silhouettes,
    select,
    sweep,
)
from prlp.risk.naming import STATE_COLUMNS, Alignment, align, name_levels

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
    extra: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """The JSON description: K, method, AIC/BIC, silhouettes, level centroids."""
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
            "n_states": len(self.labels),
            "approximate": bool(self.sweep.approximate),
            "aic": curve("aic"),
            "bic": curve("bic"),
            "aic_paper": curve("aic_paper"),
            "bic_paper": curve("bic_paper"),
            "silhouette": self.silhouettes["own"],
            "silhouette_standardised": self.silhouettes["standardised"],
            "levels": level_centroids,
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


def discover_levels(
    features: pd.DataFrame,
    params: ClusteringParams,
    seed: int,
    reference: dict[str, Any] | None = None,
) -> LevelDiscovery:
    """Sweep K, select K and method, cluster each feature set, name the levels.

    Both methods are swept when ``params.method`` is ``auto``; a pinned method is swept alone.

    Args:
        features: Features table.
        params: ``risk.clustering`` parameters.
        seed: Random seed.
        reference: A previous ``clusters.json`` description (the champion's); when given, the
            S_all clusters take its names by Hungarian alignment of centroids.

    Returns:
        The discovery.
    """
    states = features[list(STATE_COLUMNS)].to_numpy(dtype=float)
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
        member_means = np.stack([states[clusterer.labels_ == c].mean(axis=0) for c in range(k)])
        clusterers[key], centroids[key] = clusterer, member_means
        names[key] = name_levels(member_means)
        labels[f"cluster_{key}" if key != "all" else "cluster"] = clusterer.labels_
    alignment = None
    if reference is not None:
        ref_centroids = np.asarray(reference["centroids"]["all"], dtype=float)
        alignment = align(
            centroids["all"],
            ref_centroids,
            reference["cluster_names"]["all"],
            np.asarray(reference["scale"], dtype=float) if len(cols) == 5 else None,
        )
        names["all"] = alignment.names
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
    )
