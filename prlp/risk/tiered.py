"""Tiered risk clustering: conflict first (TTC), then space (KPCA-KMC inside each tier).

The paper reads its four levels as a 2 x 2 table: low/high TTC x near/far-or-fast (section 3.2:
Dangerous and Alert have a small TTC, Jointly and Independently Safe a large one). On data where
low-TTC states are a minority (KITTI, VCI-DUT, a synthetic fleet), K = 4 KMeans on the whole
state spends its clusters on the spatial spread of the many safe states and finds one low-TTC
cluster only, so one of the risky levels has no cluster. :class:`TieredClusterer` follows the
2 x 2 reading instead:

* **Tier 1** splits the states on TTC alone with the exact 1-D 2-means (:func:`two_means_split`:
  the split of the sorted TTC values with the least within-tier sum of squares, deterministic,
  no seed). The split point is the midpoint of the two tier means, learned from the data; it is
  not the naming threshold ``risk.naming.ttc_low_s``.
* **Tier 2** runs the paper's KPCA-KMC (:class:`prlp.risk.clustering.RiskClusterer` with
  ``standardize=False``, the same options and seed) with
  ``K // 2`` clusters on the low-TTC tier and ``K - K // 2`` on the high-TTC tier, on the full
  state standardised **once, on all the states** (``scaler_``, the level definition's scale).

**Why one standardisation, not one per tier.** Inside a tier the TTC is what the tier already
cut: in the high tier most states sit at the TTC cap (10 s) and the rest form a short tail, in
the low tier it spans a few seconds. Standardising within the tier stretches that leftover TTC
spread (and any other column the tier happens to narrow) back to unit variance, so it weighs as
much as position; and that stretch factor depends on which scenes are in the data (the in-tier
TTC standard deviation of KITTI's high tier was 0.13-0.84 s over four scene resamples). The
leading kernel principal components inside a tier are nearly degenerate (on KITTI and VCI-DUT the
first two carry 25-43 % and 20-26 % of the six leading eigenvalues), so such rescaling rotates
the K = 2 split from one resample to the next. With the whole data's scale the tier's own
spread decides, in the same units for both tiers and the naming (issue 14: bootstrap
stability of :mod:`prlp.risk.stability`).

Out of sample a state goes to its tier by the split point, then to that tier's nearest KMeans
centre. Clusters ``0 .. K//2 - 1`` are the low-TTC tier's, the rest the high-TTC tier's. Whether
the result names the four levels is decided by :mod:`prlp.risk.naming`, as for every method.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.preprocessing import StandardScaler

from prlp.risk.clustering import RiskClusterer, cluster_means


def two_means_split(values: np.ndarray) -> float:
    """Split point of the exact 1-D 2-means of ``values``.

    Tries every split of the sorted values between two distinct values and keeps the one with
    the least within-group sum of squares (ties: the lowest split); returns the midpoint of the
    two group means, which is the nearest-centre boundary of the optimum.

    Args:
        values: 1-D values with at least two distinct ones.

    Returns:
        The split point; states with a value ``<=`` it form the low tier.

    Raises:
        ValueError: Fewer than two distinct values.
    """
    v = np.sort(np.asarray(values, dtype=float).ravel())
    n = len(v)
    cuts = np.flatnonzero(np.diff(v) > 0) + 1  # sizes of the low group at each valid split
    if len(cuts) == 0:
        raise ValueError("two_means_split needs at least two distinct values")
    csum, csq = np.cumsum(v), np.cumsum(v**2)
    total, total_sq = csum[-1], csq[-1]
    left_n, left_s, left_q = cuts.astype(float), csum[cuts - 1], csq[cuts - 1]
    right_n, right_s, right_q = n - left_n, total - left_s, total_sq - left_q
    within = (left_q - left_s**2 / left_n) + (right_q - right_s**2 / right_n)
    best = int(np.argmin(within))
    return float((left_s[best] / left_n[best] + right_s[best] / right_n[best]) / 2)


class TieredClusterer(ClusterMixin, BaseEstimator):
    """Split states on TTC (1-D 2-means), then KPCA-KMC inside each tier.

    Args:
        n_clusters: Number of clusters K (``K // 2`` in the low-TTC tier, at least 2).
        ttc_column: Index of the TTC column in the input.
        gamma: RBF width of KPCA on standardised inputs (None = 1 / n_features).
        n_components: Kernel principal components kept by KPCA-KMC.
        exact_max_states: Above this many states of a tier use the Nyström approximation.
        nystrom_components: Nyström landmarks of the approximate KPCA.
        n_init: KMeans restarts.
        random_state: Seed (the same for both tiers).

    Attributes:
        threshold_: Learned TTC split point (s): ``ttc <= threshold_`` is the low tier.
        tier_clusters_: Clusters of the (low, high) tier.
        tier_models_: Fitted :class:`RiskClusterer` (KPCA-KMC, no own standardisation) of the
            (low, high) tier.
        scaler_: Standardisation of the whole input, used inside both tiers.
        labels_: Cluster of every training state, 0..K-1.
        centroids_: Cluster means in the input units, shape (K, n_features).
        approximate_: Whether either tier used the approximation.
        n_features_in_: Number of input columns.
    """

    def __init__(
        self,
        n_clusters: int = 4,
        ttc_column: int = -1,
        gamma: float | None = None,
        n_components: int = 5,
        exact_max_states: int = 4000,
        nystrom_components: int = 300,
        n_init: int = 10,
        random_state: int = 0,
    ) -> None:
        self.n_clusters = n_clusters
        self.ttc_column = ttc_column
        self.gamma = gamma
        self.n_components = n_components
        self.exact_max_states = exact_max_states
        self.nystrom_components = nystrom_components
        self.n_init = n_init
        self.random_state = random_state

    def _space(self, x: np.ndarray) -> np.ndarray:
        """States in the whole input's standardised units (the space of both tiers)."""
        return self.scaler_.transform(x)

    def _fit_tier(self, z: np.ndarray, k: int) -> RiskClusterer:
        """KPCA-KMC with ``k`` clusters of one tier's states, already standardised."""
        return RiskClusterer(
            n_clusters=k,
            method="kpca_kmc",
            gamma=self.gamma,
            n_components=self.n_components,
            exact_max_states=self.exact_max_states,
            nystrom_components=self.nystrom_components,
            n_init=self.n_init,
            random_state=self.random_state,
            standardize=False,
        ).fit(z)

    def fit(self, X: np.ndarray, y: object = None) -> TieredClusterer:  # noqa: N803
        """Cluster the states ``X`` (n, n_features) in input units.

        Raises:
            ValueError: K < 2, not a 2-D array, one TTC value only, or a tier with no more
                states than its clusters.
        """
        x = np.asarray(X, dtype=float)
        if self.n_clusters < 2:
            raise ValueError("TieredClusterer needs n_clusters >= 2 (one cluster per tier)")
        if x.ndim != 2 or len(x) <= self.n_clusters:
            raise ValueError(f"need a 2-D array with more than {self.n_clusters} rows")
        self.n_features_in_ = x.shape[1]
        self.scaler_ = StandardScaler().fit(x)
        z = self._space(x)
        self.threshold_ = two_means_split(x[:, self.ttc_column])
        low = x[:, self.ttc_column] <= self.threshold_
        k_low = self.n_clusters // 2
        self.tier_clusters_ = (k_low, self.n_clusters - k_low)
        labels = np.empty(len(x), dtype=int)
        models = []
        offset = 0
        for mask, k in zip((low, ~low), self.tier_clusters_, strict=True):
            if mask.sum() <= k:
                raise ValueError(
                    f"a TTC tier has {int(mask.sum())} states, need more than its {k} clusters"
                )
            model = self._fit_tier(z[mask], k)
            labels[mask] = model.labels_ + offset
            models.append(model)
            offset += k
        self.tier_models_ = tuple(models)
        self.labels_ = labels
        self.approximate_ = any(m.approximate_ for m in models)
        self.centroids_ = cluster_means(x, labels, self.n_clusters)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Cluster of new states: tier by the split point, then that tier's nearest centre."""
        x = np.asarray(X, dtype=float)
        low = x[:, self.ttc_column] <= self.threshold_
        z = self._space(x)
        out = np.empty(len(x), dtype=int)
        offset = 0
        for mask, model, k in zip((low, ~low), self.tier_models_, self.tier_clusters_, strict=True):
            if mask.any():
                out[mask] = model.predict(z[mask]) + offset
            offset += k
        return out
