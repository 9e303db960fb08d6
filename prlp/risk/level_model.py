"""A fitted level model: cluster states (training folds only), name or align, label new states."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prlp.config import ClusteringParams, NamingParams
from prlp.errors import InputError, located
from prlp.risk.clustering import RiskClusterer, cluster_means
from prlp.risk.definition import align_to
from prlp.risk.naming import STATE_COLUMNS, check_names, name_levels
from prlp.risk.symmetry import embed_states
from prlp.risk.tiered import TieredClusterer

Clusterer = RiskClusterer | TieredClusterer
"""A fitted clustering of states (both have ``scaler_``, ``labels_``, ``predict``)."""


def make_clusterer(
    params: ClusteringParams, k: int, method: str, seed: int, columns: list[int] | None = None
) -> Clusterer:
    """The clusterer of ``method`` reading ``columns`` of ``STATE_COLUMNS`` (None = all five).

    ``tiered`` needs the TTC column; on a feature set without it (the paper's S_p, S_v of
    Fig. 10) it falls back to ``kpca_kmc``, which is what ``tiered`` runs inside each tier.
    """
    cols = list(range(len(STATE_COLUMNS))) if columns is None else list(columns)
    ttc = STATE_COLUMNS.index("ttc")
    embedding = embedding_options(params)
    if method == "tiered" and ttc in cols:
        return TieredClusterer(
            n_clusters=k, ttc_column=cols.index(ttc), random_state=seed, **embedding
        )
    return RiskClusterer(
        n_clusters=k,
        method="kpca_kmc" if method == "tiered" else method,  # type: ignore[arg-type]
        n_neighbors=params.sc_neighbors,
        random_state=seed,
        **embedding,
    )


def embedding_options(params: ClusteringParams) -> dict[str, Any]:
    """The KPCA / Nystroem options of ``risk.clustering`` every clusterer takes."""
    return {
        "gamma": params.kpca_gamma,
        "n_components": params.kpca_components,
        "exact_max_states": params.exact_max_states,
        "nystrom_components": params.nystrom_components,
    }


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

    A new state takes the cluster of the **nearest training state** (in the clusterer's
    standardised input space): a training state keeps its own cluster, and a state unlike any
    seen in training takes the level of the most similar one. The clusterer's own out-of-sample
    rule (nearest centre in the RBF-KPCA embedding) is not used: far from every training state
    the RBF features vanish, so such states all fall on the centre nearest the embedding's
    origin. Measured on KITTI scene folds: test states so labelled Dangerous lay 1.67
    standardised units from any training state (training neighbours: 0.05) and their nearest
    training state was Dangerous for 43 % of them.

    Attributes:
        clusterer: Fitted clusterer of the S_all (or S_TTC) columns.
        columns: Indices into ``STATE_COLUMNS`` the clusterer reads.
        names: Level name of every cluster.
        centroids: (K, 5) member means (mirror-canonical when ``mirror``).
        missing: Levels whose guard no named cluster satisfies.
        mirror: States are embedded mirror-canonically before clustering.
        reference: The training states (standardised ``columns``) and their clusters, or None
            to use the clusterer's own rule.
    """

    clusterer: Clusterer
    columns: list[int]
    names: list[str]
    centroids: np.ndarray
    missing: list[str]
    mirror: bool = False
    reference: tuple[np.ndarray, np.ndarray] | None = None
    _tree: Any = field(default=None, init=False, repr=False, compare=False)

    def clusters(self, states: np.ndarray) -> np.ndarray:
        """Cluster of raw states (n, 5) in ``STATE_COLUMNS`` order (out of sample)."""
        embedded = embed_states(states, STATE_COLUMNS, self.mirror)[:, self.columns]
        if self.reference is None:
            return self.clusterer.predict(embedded)
        _, nearest = self._query(embedded)
        return np.asarray(self.reference[1])[nearest]

    def nearest_distance(self, states: np.ndarray) -> np.ndarray:
        """Distance of raw states (n, 5) to the nearest training state (standardised units).

        NaN without training states (``reference`` None). Far states (beyond about 1) are ones
        the definition has to extrapolate to.
        """
        if self.reference is None:
            return np.full(len(states), np.nan)
        embedded = embed_states(states, STATE_COLUMNS, self.mirror)[:, self.columns]
        distance, _ = self._query(embedded)
        return np.asarray(distance, dtype=float)

    def _query(self, embedded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._tree is None:
            from scipy.spatial import cKDTree

            assert self.reference is not None
            self._tree = cKDTree(self.reference[0])
        distance, nearest = self._tree.query(self.clusterer.scaler_.transform(embedded), k=1)
        return np.asarray(distance), np.asarray(nearest, dtype=int)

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
        reference: A level definition (:func:`prlp.risk.definition.read_definition`) to align
            to; None = rule names.
        columns: Columns clustered (default: ``params.features``).
        mirror: Embed states mirror-canonically (None = ``params.mirror_symmetric``).

    Returns:
        The fitted level model.
    """
    mirror = params.mirror_symmetric if mirror is None else bool(mirror)
    embedded = embed_states(states, STATE_COLUMNS, mirror)
    cols = columns if columns is not None else [STATE_COLUMNS.index(c) for c in params.features]
    clusterer = make_clusterer(params, k, method, seed, cols).fit(embedded[:, cols])
    means = cluster_means(embedded, clusterer.labels_, k, empty=np.nan)
    if reference is not None and len(cols) == len(STATE_COLUMNS):
        names = align_to(means, reference, mirror, naming).names
    else:
        names = name_levels(means, naming)
    training = (clusterer.scaler_.transform(embedded[:, cols]), np.asarray(clusterer.labels_))
    missing = check_names(means, names, naming)
    return LevelModel(clusterer, cols, names, means, missing, mirror, training)
