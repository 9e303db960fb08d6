"""Risk-level discovery by clustering pedestrian feature states (paper section 2.3, eqs. 12–19).

:class:`RiskClusterer` standardises the states, embeds them (:mod:`prlp.risk.embedding`) and runs
KMeans in the embedding:

* ``kpca_kmc``: RBF kernel PCA + KMeans (KPCA-KMC).
* ``sc``: spectral clustering, KMeans on the first K Laplacian eigenvectors of a Gaussian kNN graph.

Above ``exact_max_states`` states the embeddings are approximated (and above 200,000 KMeans is
MiniBatchKMeans), so a million states cluster in minutes.

The choice of K and of the method (the K sweep with the paper's AIC/BIC and silhouettes, the
documented selection rule) lives in :mod:`prlp.risk.selection`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.cluster import KMeans, MiniBatchKMeans
from sklearn.preprocessing import StandardScaler

from prlp.risk.embedding import KpcaEmbedding, SpectralEmbedding, default_gamma

Method = Literal["kpca_kmc", "sc", "tiered"]
METHODS: tuple[Method, ...] = ("kpca_kmc", "sc")
"""Methods the K sweep runs (one embedding of all states each)."""
CANDIDATES: tuple[Method, ...] = ("kpca_kmc", "sc", "tiered")
"""Methods ``risk.clustering.method: auto`` chooses among (``tiered``: :mod:`prlp.risk.tiered`)."""


MINIBATCH_ABOVE = 200_000
"""Above this many states KMeans is MiniBatchKMeans (the embedding has only a few dimensions, so
full Lloyd iterations stay cheap up to here)."""


def make_kmeans(
    embedding: np.ndarray, k: int, approximate: bool, n_init: int, seed: int
) -> KMeans | MiniBatchKMeans:
    """KMeans fitted on an embedding (MiniBatchKMeans on a large approximate one)."""
    if approximate and len(embedding) > MINIBATCH_ABOVE:
        return MiniBatchKMeans(
            n_clusters=k, batch_size=8192, n_init=3, random_state=seed, max_no_improvement=20
        ).fit(embedding)
    return KMeans(n_clusters=k, n_init=n_init, random_state=seed).fit(embedding)


class RiskClusterer(ClusterMixin, BaseEstimator):
    """KPCA-KMC or spectral clustering of standardised feature states.

    Args:
        n_clusters: Number of clusters K.
        method: ``"kpca_kmc"`` or ``"sc"``.
        gamma: RBF width of KPCA on standardised inputs (None = 1 / n_features).
        n_components: Kernel principal components kept by KPCA-KMC.
        n_neighbors: kNN graph neighbours of spectral clustering.
        exact_max_states: Above this many states use the approximations.
        nystrom_components: Nyström landmarks of the approximate KPCA.
        n_init: KMeans restarts (exact mode; MiniBatchKMeans uses 3).
        random_state: Seed.
        standardize: Standardise the input first (False: it is already in the clustering's
            units, e.g. a TTC tier of :class:`prlp.risk.tiered.TieredClusterer`).

    Attributes:
        scaler_: The fitted standardisation (the identity when not ``standardize``).
        embedding_: The clustering-space coordinates of the training states.
        labels_: Cluster of every training state, 0..K-1.
        cluster_centers_: KMeans centres in the embedding space.
        centroids_: Cluster means in the input units, shape (K, n_features).
        approximate_: Whether the approximation was used.
    """

    def __init__(
        self,
        n_clusters: int = 4,
        method: Method = "kpca_kmc",
        gamma: float | None = None,
        n_components: int = 5,
        n_neighbors: int = 10,
        exact_max_states: int = 4000,
        nystrom_components: int = 300,
        n_init: int = 10,
        random_state: int = 0,
        standardize: bool = True,
    ) -> None:
        self.n_clusters = n_clusters
        self.method = method
        self.gamma = gamma
        self.n_components = n_components
        self.n_neighbors = n_neighbors
        self.exact_max_states = exact_max_states
        self.nystrom_components = nystrom_components
        self.n_init = n_init
        self.random_state = random_state
        self.standardize = standardize

    def make_embedding(
        self, n_features: int, n_components: int
    ) -> KpcaEmbedding | SpectralEmbedding:
        """The (unfitted) embedding of this method for states of ``n_features`` columns."""
        if self.method == "kpca_kmc":
            return KpcaEmbedding(
                gamma=default_gamma(n_features, self.gamma),
                n_components=self.n_components,
                exact_max_states=self.exact_max_states,
                nystrom_components=self.nystrom_components,
                random_state=self.random_state,
            )
        if self.method == "sc":
            return SpectralEmbedding(
                n_components=n_components,
                n_neighbors=self.n_neighbors,
                exact_max_states=self.exact_max_states,
                random_state=self.random_state,
            )
        raise ValueError(f"unknown clustering method {self.method!r}; expected one of {METHODS}")

    def fit(self, X: np.ndarray, y: object = None) -> RiskClusterer:  # noqa: N803
        """Cluster the states ``X`` (n, n_features) in input units."""
        x = np.asarray(X, dtype=float)
        if x.ndim != 2 or len(x) <= self.n_clusters:
            raise ValueError(f"need a 2-D array with more than {self.n_clusters} rows")
        self.scaler_ = StandardScaler(with_mean=self.standardize, with_std=self.standardize).fit(x)
        z = self.scaler_.transform(x)
        self._embedder = self.make_embedding(x.shape[1], self.n_clusters)
        self.embedding_ = self._embedder.fit_transform(z)
        self.approximate_ = bool(self._embedder.approximate)
        self._fit_kmeans(self.embedding_)
        self.centroids_ = cluster_means(x, self.labels_, self.n_clusters)
        return self

    def _fit_kmeans(self, embedding: np.ndarray) -> None:
        km = make_kmeans(
            embedding, self.n_clusters, self.approximate_, self.n_init, self.random_state
        )
        self._kmeans = km
        self.cluster_centers_ = km.cluster_centers_
        self.labels_ = km.predict(embedding)

    def transform(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Embed new states (input units) into the clustering space."""
        return self._embedder.transform(self.scaler_.transform(np.asarray(X, dtype=float)))

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Cluster of new states (out-of-sample extension of the embedding, nearest centre)."""
        return self._kmeans.predict(self.transform(X))


def cluster_means(x: np.ndarray, labels: np.ndarray, k: int, *, empty: float = 0.0) -> np.ndarray:
    """Member mean of every cluster (k, n_columns); ``empty`` fills the row of an empty one."""
    counts = np.bincount(labels, minlength=k).astype(float)
    sums = np.zeros((k, x.shape[1]))
    np.add.at(sums, labels, x)
    means = sums / np.maximum(counts, 1.0)[:, None]
    means[counts == 0] = empty
    return means
