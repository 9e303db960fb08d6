"""Low-dimensional embeddings the risk clusterings run KMeans in (paper section 2.3).

Two embeddings, each exact on small data and approximated above ``exact_max_states``:

* **KPCA**: RBF kernel PCA. Approximation: a Nyström feature map on ``nystrom_components``
  landmarks followed by linear PCA (fitted on a sample, applied in chunks). PCA of the Nyström
  features is kernel PCA with the approximated kernel, so both give the same projection up to the
  signs of the axes, which KMeans does not see.
* **Spectral**: the eigenvectors of the normalised Laplacian of a symmetric k-nearest-neighbour
  graph with Gaussian similarity ``exp(-d² / (2σ²))`` (σ = median neighbour distance).
  Approximation: the exact embedding of a random sample of ``exact_max_states`` states, extended to
  every other state by the Gaussian-weighted mean of its nearest sample states' embeddings
  (the Nyström out-of-sample extension of a kNN graph).

Inputs are already standardised (see :class:`prlp.risk.clustering.RiskClusterer`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.linalg import eigh
from sklearn.decomposition import PCA, KernelPCA
from sklearn.kernel_approximation import Nystroem
from sklearn.neighbors import NearestNeighbors

CHUNK_ROWS = 50_000
"""Rows transformed at a time by the approximations (bounds memory at ~CHUNK x landmarks)."""

PCA_FIT_ROWS = 20_000
"""States of the sample the approximate KPCA fits its PCA on."""


def default_gamma(n_features: int, gamma: float | None) -> float:
    """RBF width: ``gamma`` if given, else ``1 / n_features`` (unit-variance inputs)."""
    return float(gamma) if gamma is not None else 1.0 / n_features


@dataclass
class KpcaEmbedding:
    """RBF kernel PCA, exact (``KernelPCA``) or Nyström + PCA.

    Attributes:
        gamma: RBF kernel width.
        n_components: Kernel principal components kept.
        exact_max_states: Largest input embedded exactly.
        nystrom_components: Landmarks of the approximation.
        random_state: Seed of landmark and sample choice.
    """

    gamma: float
    n_components: int
    exact_max_states: int
    nystrom_components: int
    random_state: int
    approximate: bool = field(default=False, init=False)
    _kpca: KernelPCA | None = field(default=None, init=False, repr=False)
    _nystroem: Nystroem | None = field(default=None, init=False, repr=False)
    _pca: PCA | None = field(default=None, init=False, repr=False)

    def fit_transform(self, z: np.ndarray) -> np.ndarray:
        """Fit on standardised states ``z`` (n, d) and return their embedding (n, n_components)."""
        n_comp = min(self.n_components, len(z) - 1)
        self.approximate = len(z) > self.exact_max_states
        if not self.approximate:
            self._kpca = KernelPCA(
                n_components=n_comp,
                kernel="rbf",
                gamma=self.gamma,
                eigen_solver="dense" if len(z) <= 1000 else "arpack",
                random_state=self.random_state,
            )
            return self._kpca.fit_transform(z)
        rng = np.random.default_rng(self.random_state)
        self._nystroem = Nystroem(
            kernel="rbf",
            gamma=self.gamma,
            n_components=min(self.nystrom_components, len(z)),
            random_state=self.random_state,
        ).fit(z)
        sample = z[rng.choice(len(z), size=min(PCA_FIT_ROWS, len(z)), replace=False)]
        self._pca = PCA(n_components=n_comp, random_state=self.random_state).fit(
            self._nystroem.transform(sample)
        )
        return self.transform(z)

    def transform(self, z: np.ndarray) -> np.ndarray:
        """Embed new standardised states."""
        if self._kpca is not None:
            return self._kpca.transform(z)
        if self._nystroem is None or self._pca is None:
            raise RuntimeError("KpcaEmbedding is not fitted")
        out = np.empty((len(z), self._pca.n_components_), dtype=float)
        for start in range(0, len(z), CHUNK_ROWS):
            part = z[start : start + CHUNK_ROWS]
            out[start : start + len(part)] = self._pca.transform(self._nystroem.transform(part))
        return out


def gaussian_knn_graph(z: np.ndarray, n_neighbors: int) -> tuple[sparse.csr_matrix, float]:
    """Symmetric kNN graph with Gaussian similarity weights.

    Args:
        z: States (n, d).
        n_neighbors: Neighbours per state.

    Returns:
        The (n, n) sparse affinity ``W = max(W, Wᵀ)`` and the width σ used.
    """
    k = min(n_neighbors, len(z) - 1)
    dist, idx = NearestNeighbors(n_neighbors=k + 1).fit(z).kneighbors(z)
    dist, idx = dist[:, 1:], idx[:, 1:]
    sigma = float(np.median(dist)) or 1e-6
    weights = np.exp(-(dist**2) / (2 * sigma**2))
    rows = np.repeat(np.arange(len(z)), k)
    w = sparse.csr_matrix((weights.ravel(), (rows, idx.ravel())), shape=(len(z), len(z)))
    return w.maximum(w.T).tocsr(), sigma


def laplacian_eigenmap(graph: sparse.csr_matrix, n_components: int) -> np.ndarray:
    """First ``n_components`` eigenvectors of the normalised Laplacian, scaled by ``1/√degree``.

    The same embedding as ``sklearn.manifold.spectral_embedding(..., drop_first=False)``, but from
    a dense symmetric eigensolver: trajectory states form near-disconnected chains in a kNN graph,
    whose almost-degenerate eigenvalues make ARPACK take minutes where ``eigh`` takes seconds.
    Signs are fixed so that each vector's largest-magnitude entry is positive.
    """
    degree = np.asarray(graph.sum(axis=1)).ravel()
    inv_sqrt = 1.0 / np.sqrt(np.maximum(degree, 1e-12))
    adjacency = graph.multiply(inv_sqrt[:, None]).multiply(inv_sqrt[None, :]).toarray()
    n = len(adjacency)
    _, vectors = eigh(adjacency, subset_by_index=[n - n_components, n - 1])
    vectors = vectors[:, ::-1] * inv_sqrt[:, None]
    signs = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(n_components)])
    return vectors * np.where(signs == 0, 1.0, signs)


@dataclass
class SpectralEmbedding:
    """Laplacian eigenmap of a Gaussian kNN graph, exact or on a sample plus extension.

    Attributes:
        n_components: Eigenvectors kept (the number of clusters in spectral clustering).
        n_neighbors: Neighbours of the kNN graph.
        exact_max_states: Largest input embedded exactly; above it a sample of this size.
        random_state: Seed of the eigen-solver and the sample.
    """

    n_components: int
    n_neighbors: int
    exact_max_states: int
    random_state: int
    approximate: bool = field(default=False, init=False)
    _anchors: np.ndarray | None = field(default=None, init=False, repr=False)
    _anchor_embedding: np.ndarray | None = field(default=None, init=False, repr=False)
    _nn: NearestNeighbors | None = field(default=None, init=False, repr=False)
    _sigma: float = field(default=1.0, init=False, repr=False)

    def fit_transform(self, z: np.ndarray) -> np.ndarray:
        """Fit on standardised states ``z`` (n, d) and return their embedding (n, n_components)."""
        self.approximate = len(z) > self.exact_max_states
        rng = np.random.default_rng(self.random_state)
        take = (
            np.sort(rng.choice(len(z), size=self.exact_max_states, replace=False))
            if self.approximate
            else np.arange(len(z))
        )
        anchors = z[take]
        graph, self._sigma = gaussian_knn_graph(anchors, self.n_neighbors)
        embedding = laplacian_eigenmap(graph, min(self.n_components, len(anchors) - 1))
        self._anchors, self._anchor_embedding = anchors, embedding
        self._nn = NearestNeighbors(n_neighbors=min(self.n_neighbors, len(anchors))).fit(anchors)
        if not self.approximate:
            return embedding
        return self.transform(z)

    def transform(self, z: np.ndarray) -> np.ndarray:
        """Out-of-sample extension: Gaussian-weighted mean of the nearest anchors' embeddings."""
        if self._nn is None or self._anchor_embedding is None:
            raise RuntimeError("SpectralEmbedding is not fitted")
        out = np.empty((len(z), self._anchor_embedding.shape[1]), dtype=float)
        for start in range(0, len(z), CHUNK_ROWS):
            part = z[start : start + CHUNK_ROWS]
            dist, idx = self._nn.kneighbors(part)
            weights = np.exp(-(dist**2) / (2 * self._sigma**2)) + 1e-300
            weights /= weights.sum(axis=1, keepdims=True)
            out[start : start + len(part)] = np.einsum(
                "nk,nkc->nc", weights, self._anchor_embedding[idx]
            )
        return out
