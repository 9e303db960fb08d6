"""Choosing K and the clustering method (paper section 2.3, eqs. 12–19).

:func:`sweep` fits the clusterers of :mod:`prlp.risk.clustering` for K = k_min..k_max with both
methods (one embedding per method) and reports the paper's AIC/BIC (eqs. 15–16), a likelihood form
of them, and mean silhouettes; :func:`select` applies the documented K/method rule.

**Why a second AIC/BIC.** Eqs. 15–16 add a penalty ``2KN`` or ``ln(M)KN`` to the raw
within-cluster sum of squares (SSE). The SSE has the units of the data and grows with the number
of states M, while the penalty is a few tens, so on standardised data the literal criteria fall
with K over the whole sweep and their minimum is always ``k_max``: they cannot choose K. The SSE
becomes commensurate with the penalty when read as a log-likelihood: for KMeans, the spherical
Gaussian model with a shared ML variance ``σ² = SSE / (M N)`` has ``-2 ln L = M N ln(SSE / (M N))
+ const``, giving ``AIC = M N ln(SSE/(MN)) + 2KN`` and ``BIC = M N ln(SSE/(MN)) + ln(M) K N``
(the X-means BIC). Both forms are reported; the selection rule uses the likelihood form.

**Selection rule** (:func:`select`): K is the minimum of the KPCA-KMC likelihood BIC when that
minimum lies strictly inside the sweep; otherwise (the BIC still falls at ``k_max``, usual on large
real data that are not K Gaussian blobs) K is the elbow of the KPCA-KMC SSE curve (the K farthest
below the chord joining its ends, on normalised axes). At that K the method with the higher mean
silhouette in the standardised feature space wins: the common space makes the two methods'
silhouettes comparable (each method's own embedding is a different space). A *degenerate*
partition, whose smallest cluster holds less than ``min_cluster_share`` of the states, loses to a
non-degenerate one: on trajectory data the kNN graph is a union of near-disconnected track chains,
and spectral clustering then tends to split off a few tiny components, which scores a high
silhouette (one big cluster far from a few outliers) while describing no risk pattern.
``risk.clustering.k`` pins K (default 4, the paper's), ``risk.clustering.method`` the method.

**Naming first** (``method: auto`` in :func:`prlp.risk.levels.discover_levels`): the candidates
are ``kpca_kmc``, ``sc`` and ``tiered`` (:mod:`prlp.risk.tiered`: TTC split first, then KPCA-KMC
inside each tier), each fitted at the chosen K (the K rule reads the KPCA-KMC sweep only). A
candidate whose clusters do not name all four levels (:mod:`prlp.risk.naming`) is not a
risk-level partition and loses to one that does; among the rest the degeneracy and silhouette
rule above decides (:func:`choose_method`). When no candidate names all four levels the rule
still picks one, says so in ``method_reason``, and the gate refuses on the missing levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.metrics import silhouette_samples, silhouette_score
from sklearn.preprocessing import StandardScaler

from prlp.risk.clustering import METHODS, Method, RiskClusterer, cluster_means, make_kmeans


def sse(points: np.ndarray, labels: np.ndarray) -> float:
    """Within-cluster sum of squared distances to the cluster means (eq. 12)."""
    k = int(labels.max()) + 1
    means = cluster_means(points, labels, k)
    return float(((points - means[labels]) ** 2).sum())


def information_criteria(total_sse: float, m: int, n: int, k: int) -> dict[str, float]:
    """AIC/BIC of a K-cluster partition of M points in N dimensions.

    Returns:
        ``aic_paper``/``bic_paper``: eqs. 15–16 literally (SSE + penalty); ``aic``/``bic``: the
        spherical-Gaussian likelihood form ``M N ln(SSE / (M N)) + penalty`` (see module doc).
    """
    loglik_term = m * n * np.log(max(total_sse, 1e-300) / (m * n))
    return {
        "aic_paper": total_sse + 2 * k * n,
        "bic_paper": total_sse + np.log(m) * k * n,
        "aic": float(loglik_term + 2 * k * n),
        "bic": float(loglik_term + np.log(m) * k * n),
    }


def silhouette(points: np.ndarray, labels: np.ndarray, sample: int, seed: int) -> float:
    """Mean silhouette (eqs. 17–19), on a random sample of ``sample`` points when larger."""
    if len(np.unique(labels)) < 2:
        return float("nan")
    size = sample if len(points) > sample else None
    try:
        return float(silhouette_score(points, labels, sample_size=size, random_state=seed))
    except ValueError:  # the sample drew one label only: a degenerate (near one-cluster) split
        return float("nan")


def cluster_silhouettes(
    points: np.ndarray, labels: np.ndarray, sample: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-point silhouettes on a sample (for Fig. 9). Returns (values, their labels).

    A degenerate partition (one cluster in the sample: a method that collapsed at this K) has
    no silhouette: its values are NaN, as :func:`silhouette` reports its mean.
    """
    rng = np.random.default_rng(seed)
    take = (
        rng.choice(len(points), size=sample, replace=False)
        if len(points) > sample
        else np.arange(len(points))
    )
    if not 2 <= len(np.unique(labels[take])) < len(take):
        return np.full(len(take), np.nan), labels[take]
    return silhouette_samples(points[take], labels[take]), labels[take]


@dataclass
class SweepResult:
    """One row per (method, K): SSE, AIC/BIC both forms, mean silhouettes in two spaces."""

    table: pd.DataFrame
    n_states: int
    approximate: bool
    labels: dict[tuple[str, int], np.ndarray]


def sweep(
    x: np.ndarray,
    ks: range | list[int],
    *,
    methods: tuple[Method, ...] = METHODS,
    gamma: float | None = None,
    n_components: int = 5,
    n_neighbors: int = 10,
    exact_max_states: int = 4000,
    nystrom_components: int = 300,
    silhouette_sample: int = 4000,
    random_state: int = 0,
) -> SweepResult:
    """Cluster ``x`` for every K in ``ks`` with each method (one embedding per method).

    Args:
        x: States (n, n_features) in input units.
        ks: Values of K.
        methods: Methods to run.
        gamma: KPCA RBF width (None = 1 / n_features).
        n_components: KPCA components.
        n_neighbors: SC kNN neighbours.
        exact_max_states: Above this, approximations.
        nystrom_components: Nyström landmarks.
        silhouette_sample: States sampled for silhouettes.
        random_state: Seed.

    Returns:
        The sweep table with columns ``method, k, sse, aic, bic, aic_paper, bic_paper,
        silhouette`` (clustering space) and ``silhouette_std`` (standardised feature space).
    """
    x = np.asarray(x, dtype=float)
    z = StandardScaler().fit_transform(x)
    ks = list(ks)
    rows = []
    all_labels: dict[tuple[str, int], np.ndarray] = {}
    approximate = False
    for method in methods:
        clusterer = RiskClusterer(
            n_clusters=max(ks),
            method=method,
            gamma=gamma,
            n_components=n_components,
            n_neighbors=n_neighbors,
            exact_max_states=exact_max_states,
            nystrom_components=nystrom_components,
            random_state=random_state,
        )
        embedder = clusterer.make_embedding(x.shape[1], max(ks))
        full = embedder.fit_transform(z)
        approximate = approximate or embedder.approximate
        for k in ks:
            space = full if method == "kpca_kmc" else full[:, :k]
            km = make_kmeans(space, k, embedder.approximate, 10, random_state)
            labels = km.predict(space)
            all_labels[(method, k)] = labels
            total = sse(space, labels)
            rows.append(
                {
                    "method": method,
                    "k": k,
                    "sse": total,
                    **information_criteria(total, len(space), space.shape[1], k),
                    "silhouette": silhouette(space, labels, silhouette_sample, random_state),
                    "silhouette_std": silhouette(z, labels, silhouette_sample, random_state),
                    "min_share": float(np.bincount(labels, minlength=k).min() / len(labels)),
                }
            )
    return SweepResult(pd.DataFrame(rows), len(x), approximate, all_labels)


def elbow(ks: list[int], values: list[float]) -> int:
    """The K of a decreasing curve farthest below the chord joining its ends (normalised axes)."""
    k = np.asarray(ks, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(k) < 3 or np.ptp(v) == 0:
        return int(k[0])
    kn = (k - k[0]) / (k[-1] - k[0])
    vn = (v - v.min()) / np.ptp(v)
    chord = vn[0] + (vn[-1] - vn[0]) * kn
    return int(k[int(np.argmax(chord - vn))])


@dataclass
class Selection:
    """The outcome of the K/method rule."""

    k: int
    method: Method
    k_rule: int
    k_reason: str
    method_reason: str


@dataclass
class Candidate:
    """One candidate partition of the method choice, at the chosen K.

    Attributes:
        silhouette_std: Mean silhouette in the standardised feature space.
        min_share: Share of the states in the smallest cluster.
        missing: Levels its naming could not give (empty = names all four).
    """

    silhouette_std: float
    min_share: float
    missing: list[str]


def select(
    result: SweepResult,
    k: int | None = None,
    method: str = "auto",
    min_share: float = 0.02,
    candidates: dict[str, Candidate] | None = None,
) -> Selection:
    """Apply the documented rule (module docstring): BIC minimum or SSE elbow, then silhouette.

    Args:
        result: A sweep over both methods.
        k: Pinned K (None = the rule's K).
        method: ``"auto"`` or a pinned method.
        min_share: A partition whose smallest cluster holds less than this share of the states
            is degenerate and loses to a non-degenerate one.
        candidates: The partitions the method is chosen among, fitted at the chosen K with
            their naming verdicts (:class:`Candidate`); a candidate that does not name all four
            levels loses to one that does. None = the sweep's rows at K, naming not judged.

    Returns:
        The chosen K and method, the K the rule alone gives and the reasons.
    """
    table = result.table
    ref = table[table.method == "kpca_kmc"] if (table.method == "kpca_kmc").any() else table
    ref = ref.sort_values("k")
    ks = ref.k.tolist()
    k_bic = int(ref.k.iloc[int(np.argmin(ref.bic.to_numpy()))])
    if ks[0] < k_bic < ks[-1]:
        k_rule, reason = k_bic, "interior minimum of the likelihood BIC"
    else:
        k_rule = elbow(ks, ref.sse.tolist())
        reason = f"BIC minimum at the sweep edge (K={k_bic}): elbow of the SSE curve"
    chosen_k = int(k) if k is not None else k_rule
    if k is not None:
        reason = f"pinned by risk.clustering.k (rule gives K={k_rule}: {reason})"
    if method != "auto":
        return Selection(chosen_k, method, k_rule, reason, "pinned by risk.clustering.method")  # type: ignore[arg-type]
    if candidates:
        best, why = choose_method(candidates, min_share)
        return Selection(chosen_k, best, k_rule, reason, why)  # type: ignore[arg-type]
    rows = table[table.k == chosen_k].set_index("method")
    if rows.empty:
        rows = table.groupby("method")[["silhouette_std", "min_share"]].mean()
    score = rows["silhouette_std"].fillna(-2.0)
    ok = rows["min_share"] >= min_share
    best = str(score[ok].idxmax() if ok.any() else score.idxmax())
    why = ", ".join(
        f"{m} {s:.3f}"
        + ("" if ok[m] else f" (degenerate: smallest cluster {rows.min_share[m]:.1%})")
        for m, s in rows["silhouette_std"].items()
    )
    return Selection(chosen_k, best, k_rule, reason, f"higher standardised-space silhouette: {why}")  # type: ignore[arg-type]


def choose_method(candidates: dict[str, Candidate], min_share: float) -> tuple[str, str]:
    """The method rule among candidate partitions: naming first, then degeneracy, silhouette.

    A candidate that does not name all four levels is not a risk-level partition and loses to
    one that does; among the remaining ones a degenerate partition (smallest cluster below
    ``min_share``) loses to a non-degenerate one, then the higher standardised-space silhouette
    wins (ties: the order of ``candidates``). When no candidate names all four levels the rule
    still picks one (the gate then refuses on the missing levels) and says so.

    Returns:
        The chosen method and the reason in words (``method_reason``).
    """
    names = list(candidates)
    named = [m for m in names if not candidates[m].missing]
    pool = named or names
    healthy = [m for m in pool if candidates[m].min_share >= min_share] or pool

    def score(m: str) -> float:
        s = candidates[m].silhouette_std
        return -2.0 if np.isnan(s) else s

    best = max(healthy, key=lambda m: (score(m), -names.index(m)))
    parts = []
    for m in names:
        c = candidates[m]
        note = "names all four levels" if not c.missing else f"missing {', '.join(c.missing)}"
        if c.min_share < min_share:
            note += f", degenerate: smallest cluster {c.min_share:.1%}"
        parts.append(f"{m}: silhouette {c.silhouette_std:.3f}, {note}")
    if not named:
        lead = "no candidate names all four levels (gate refuses); higher silhouette among all"
    elif len(named) == 1:
        lead = f"the only candidate that names all four levels is {best}"
    else:
        lead = "higher standardised-space silhouette among the candidates naming all four levels"
    return best, f"{lead}: " + "; ".join(parts)
