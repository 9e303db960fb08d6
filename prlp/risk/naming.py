"""Name clusters as the paper's risk levels, and align a new clustering to a reference one.

**Naming rule** (from cluster centroids in input units: means of ``x, y, vx, vy, ttc`` over each
cluster's members, whatever features the clustering used), following the paper's cluster
descriptions (section 3.3.3):

1. *TTC splits risky from safe.* The ``K // 2`` clusters with the lowest centroid TTC are risky,
   the others safe (K = 4: two and two, as in the paper).
2. *Range splits within each group.* In each group, clusters are ordered by centroid range
   ``hypot(x, y)`` (ties: larger closing speed counts as farther); the nearer half (rounded up)
   gets the near name, the rest the far name:

   * risky & near → **Dangerous** (low TTC, close and closing);
   * risky & far → **Alert** (low TTC while farther, i.e. approaching faster);
   * safe & near → **Jointly Safe** (high TTC, close: passing in front by agreement);
   * safe & far → **Independently Safe** (high TTC, far).

For K ≠ 4 several clusters can share a name (the level is then their union; classifiers learn
levels, not clusters) and for K < 4 some levels are absent. A group of one takes the near name,
so with K = 2 or 3 the only risky cluster is Dangerous, the conservative choice.

**Alignment** (:func:`align`): the new clusters are matched to a reference clustering's clusters by
the Hungarian algorithm on the distance between centroids, measured in the reference's
standardised units, and take the reference's names; unmatched clusters (K_new > K_ref) are named
by the rule. The centroid shift of every matched pair is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from prlp import LEVELS

STATE_COLUMNS: tuple[str, ...] = ("x", "y", "vx", "vy", "ttc")
"""Columns of a centroid, in order (the paper's S_all)."""

DANGEROUS, ALERT, JOINTLY_SAFE, INDEPENDENTLY_SAFE = (
    "Dangerous",
    "Alert",
    "Jointly Safe",
    ("Independently Safe"),
)
assert set(LEVELS) == {DANGEROUS, ALERT, JOINTLY_SAFE, INDEPENDENTLY_SAFE}


def closing_speed(centroids: np.ndarray) -> np.ndarray:
    """Speed of approach ``-v·p/|p|`` of centroids (K, 5) in ``STATE_COLUMNS`` order."""
    p, v = centroids[:, 0:2], centroids[:, 2:4]
    rng = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-9)
    return -(p * v).sum(axis=1) / rng


def name_levels(centroids: np.ndarray) -> list[str]:
    """Name each cluster by the rule in the module docstring.

    Args:
        centroids: (K, 5) cluster means of ``x, y, vx, vy, ttc`` (m, m/s, s).

    Returns:
        The level name of every cluster, in cluster order.
    """
    c = np.asarray(centroids, dtype=float)
    if c.ndim != 2 or c.shape[1] != len(STATE_COLUMNS):
        raise ValueError(f"centroids must have shape (K, {len(STATE_COLUMNS)}), got {c.shape}")
    k = len(c)
    by_ttc = np.lexsort((np.arange(k), c[:, 4]))
    n_risky = max(k // 2, 1) if k > 1 else 0
    groups = (
        (by_ttc[:n_risky], DANGEROUS, ALERT),
        (by_ttc[n_risky:], JOINTLY_SAFE, INDEPENDENTLY_SAFE),
    )
    rng = np.hypot(c[:, 0], c[:, 1])
    closing = closing_speed(c)
    names = [""] * k
    for members, near, far in groups:
        if len(members) == 0:
            continue
        order = members[np.lexsort((closing[members], rng[members]))]
        n_near = (len(order) + 1) // 2
        for rank, cluster in enumerate(order):
            names[int(cluster)] = near if rank < n_near else far
    return names


@dataclass
class Alignment:
    """Result of aligning a new clustering to a reference.

    Attributes:
        names: Level name of every new cluster.
        mapping: New cluster → matched reference cluster (absent when unmatched).
        shift: Per matched new cluster, centroid distance to its reference (standardised units).
        mean_shift: Mean of ``shift``.
    """

    names: list[str]
    mapping: dict[int, int]
    shift: dict[int, float]
    mean_shift: float


def align(
    centroids: np.ndarray,
    reference: np.ndarray,
    reference_names: list[str],
    scale: np.ndarray | None = None,
) -> Alignment:
    """Match new clusters to reference clusters (Hungarian) and copy the reference names.

    Args:
        centroids: New centroids (K_new, d) in input units.
        reference: Reference centroids (K_ref, d) in input units.
        reference_names: Names of the reference clusters.
        scale: Per-feature scale (the reference's standard deviations); None = unit.

    Returns:
        The alignment (names, mapping, centroid shifts).
    """
    new = np.asarray(centroids, dtype=float)
    ref = np.asarray(reference, dtype=float)
    s = np.ones(new.shape[1]) if scale is None else np.asarray(scale, dtype=float)
    cost = np.linalg.norm((new[:, None, :] - ref[None, :, :]) / s, axis=2)
    rows, cols = linear_sum_assignment(cost)
    names = name_levels(new) if new.shape[1] == len(STATE_COLUMNS) else ["" for _ in new]
    mapping = {int(r): int(c) for r, c in zip(rows, cols, strict=True)}
    for r, c in mapping.items():
        names[r] = reference_names[c]
    shift = {r: float(cost[r, c]) for r, c in mapping.items()}
    return Alignment(names, mapping, shift, float(np.mean(list(shift.values()))))
