"""Name clusters as the paper's risk levels, and align a new clustering to a reference one.

**Naming rule** (:func:`name_clusters`), from cluster centroids in input units (means of
``x, y, vx, vy, ttc`` over each cluster's members, whatever features the clustering used). Each
level has a *guard* taken from the paper's descriptions (section 3.3.3), with the thresholds of
``risk.naming`` in ``params.yaml`` (range ``r = hypot(x, y)``, closing speed ``c = -v·p/|p|``,
longitudinal speed ``|vx|``, lateral drift ``d = sign(y)·vy``, positive when the pedestrian moves
away from the vehicle's path):

* **Dangerous**: low TTC (``ttc <= ttc_low_s``) and close (``r <= near_m``);
* **Alert**: low TTC, and either *absolutely* far or fast (``r > near_m`` or
  ``c >= fast_closing_mps``) or *relatively* far or fast compared with the cluster named
  Dangerous ``D`` (``r > r_D`` or ``c > c_D``). The paper's words are relative: City "TTC is
  small, the pedestrian is *relatively* far from the vehicle but with a high approaching speed";
  Campus "similar to Cluster #3 [Dangerous], TTC is small" (it differs by side). The TTC guard
  stays absolute: an Alert cluster always has ``ttc <= ttc_low_s``;
* **Jointly Safe**: high TTC (``ttc >= ttc_high_s``), close, slow longitudinally
  (``|vx| <= slow_longitudinal_mps``);
* **Independently Safe**: high TTC, and far or moving away (``c <= 0`` or ``d > 0``).

Among the clusters that pass a level's guard, the level prefers (Hungarian assignment of the four
levels to the K clusters, each cluster named at most once): Dangerous the nearest with the lowest
TTC, Alert the farthest or fastest-approaching, Jointly Safe the nearest and slowest,
Independently Safe the farthest or fastest-receding. Because Alert's relative guard depends on
which cluster is Dangerous, the assignment is solved once for every cluster ``D`` that passes
Dangerous's guard (Dangerous fixed to ``D``) and the cheapest assignment wins (ties: the lowest
``D``); with no such cluster Dangerous is missing and Alert has its absolute guard only. To
recompute the names by hand: list the clusters passing each guard, try each Dangerous candidate,
and keep the assignment that gives the most levels, riskier levels first, then the best
preferences. When not every level can be given, the riskier levels win (Dangerous before Alert
before Jointly Safe before Independently Safe: the conservative choice). A level no cluster can
take (its guard fails everywhere, or the only candidates are taken by other levels) is
**missing**: :attr:`Naming.ok` is false and the gate refuses the model. Clusters left without a
level (K > 4, or a missing level) join the level, among those whose guard they pass, of the most
similar named cluster (centroid quantities in units of the thresholds), or, when they pass no
guard, the level of lowest guard violation; they are listed in :attr:`Naming.unguarded`. The
names are never arbitrary: a reader can recompute them from the centroids and the thresholds.

**Alignment** (:func:`align`): the new clusters are matched to a reference clustering's clusters by
the Hungarian algorithm on the distance between centroids, measured in the reference's
standardised units, and take the reference's names; unmatched clusters (K_new > K_ref) are named
by the rule. The centroid shift of every matched pair is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from prlp import LEVELS
from prlp.config import NamingParams

STATE_COLUMNS: tuple[str, ...] = ("x", "y", "vx", "vy", "ttc")
"""Columns of a centroid, in order (the paper's S_all)."""

DANGEROUS, ALERT, JOINTLY_SAFE, INDEPENDENTLY_SAFE = (
    "Dangerous",
    "Alert",
    "Jointly Safe",
    "Independently Safe",
)
assert set(LEVELS) == {DANGEROUS, ALERT, JOINTLY_SAFE, INDEPENDENTLY_SAFE}

ORDER: tuple[str, ...] = (DANGEROUS, ALERT, JOINTLY_SAFE, INDEPENDENTLY_SAFE)
"""Levels in the order the rule assigns them (the risky ones first)."""

_INFEASIBLE = 1e6
_PRIORITY = {DANGEROUS: 8e3, ALERT: 4e3, JOINTLY_SAFE: 2e3, INDEPENDENTLY_SAFE: 1e3}
"""When fewer levels than four can be given (K < 4, failed guards), which ones win:
lexicographically Dangerous, Alert, Jointly Safe, Independently Safe (the conservative order).
Constant over complete assignments, so it never changes a K >= 4 naming that covers all levels."""


def closing_speed(centroids: np.ndarray) -> np.ndarray:
    """Speed of approach ``-v·p/|p|`` of centroids (K, 5) in ``STATE_COLUMNS`` order."""
    p, v = centroids[:, 0:2], centroids[:, 2:4]
    rng = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-9)
    return -(p * v).sum(axis=1) / rng


def rule_text(rule: NamingParams) -> str:
    """The naming rule in plain words with its thresholds (``naming.rule`` of the metrics)."""
    return (
        f"Dangerous: TTC <= {rule.ttc_low_s:g} s and range <= {rule.near_m:g} m; "
        f"Alert: TTC <= {rule.ttc_low_s:g} s and (range > {rule.near_m:g} m or closing speed "
        f">= {rule.fast_closing_mps:g} m/s, or relatively: farther than the Dangerous centroid "
        "or closing faster than it); "
        f"Jointly Safe: TTC >= {rule.ttc_high_s:g} s, range <= {rule.near_m:g} m and |vx| <= "
        f"{rule.slow_longitudinal_mps:g} m/s; "
        f"Independently Safe: TTC >= {rule.ttc_high_s:g} s and (range > {rule.near_m:g} m or "
        "moving away: closing speed <= 0 or lateral drift away from the path > 0); "
        "centroid means, one cluster per level (Hungarian on the level preferences)"
    )


def _quantities(c: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "range": np.hypot(c[:, 0], c[:, 1]),
        "closing": closing_speed(c),
        "vx_abs": np.abs(c[:, 2]),
        "drift": np.sign(c[:, 1]) * c[:, 3],
        "ttc": c[:, 4],
    }


def _distance(q: np.ndarray, a: int, b: int) -> float:
    return float(np.linalg.norm(q[a] - q[b]))


def guards(
    centroids: np.ndarray, rule: NamingParams, dangerous: int | None = None
) -> dict[str, np.ndarray]:
    """Which clusters pass each level's guard: ``{level: bool array (K,)}``.

    Args:
        centroids: (K, 5) centroids.
        rule: Thresholds.
        dangerous: The cluster named Dangerous, for Alert's relative guard (None = absolute
            guard only). Dangerous's own guard is absolute either way.
    """
    q = _quantities(np.asarray(centroids, dtype=float))
    low, high = q["ttc"] <= rule.ttc_low_s, q["ttc"] >= rule.ttc_high_s
    near = q["range"] <= rule.near_m
    far_or_fast = ~near | (q["closing"] >= rule.fast_closing_mps)
    if dangerous is not None:
        d = int(dangerous)
        far_or_fast = far_or_fast | (q["range"] > q["range"][d]) | (q["closing"] > q["closing"][d])
    return {
        DANGEROUS: low & near,
        ALERT: low & far_or_fast,
        JOINTLY_SAFE: high & near & (q["vx_abs"] <= rule.slow_longitudinal_mps),
        INDEPENDENTLY_SAFE: high & (~near | (q["closing"] <= 0) | (q["drift"] > 0)),
    }


def _preferences(centroids: np.ndarray, rule: NamingParams) -> dict[str, np.ndarray]:
    """Cost of giving each level to each cluster (lower = better), dimensionless."""
    q = _quantities(centroids)
    r = q["range"] / rule.near_m
    c = q["closing"] / rule.fast_closing_mps
    return {
        DANGEROUS: r + q["ttc"] / max(rule.ttc_low_s, 1e-9),
        ALERT: -r - c,
        JOINTLY_SAFE: r + q["vx_abs"] / rule.slow_longitudinal_mps,
        INDEPENDENTLY_SAFE: -r + c,
    }


def _violation(centroids: np.ndarray, rule: NamingParams) -> dict[str, np.ndarray]:
    """How far each cluster is from passing each guard (0 = passes; for unguarded clusters)."""
    q = _quantities(centroids)
    low = np.maximum(q["ttc"] - rule.ttc_low_s, 0) / rule.ttc_low_s
    high = np.maximum(rule.ttc_high_s - q["ttc"], 0) / rule.ttc_high_s
    near = np.maximum(q["range"] - rule.near_m, 0) / rule.near_m
    far = np.maximum(rule.near_m - q["range"], 0) / rule.near_m
    fast = np.maximum(rule.fast_closing_mps - q["closing"], 0) / rule.fast_closing_mps
    slow = np.maximum(q["vx_abs"] - rule.slow_longitudinal_mps, 0) / rule.slow_longitudinal_mps
    away = np.minimum(np.maximum(q["closing"], 0), np.maximum(-q["drift"], 0) + 1e-9)
    return {
        DANGEROUS: low + near,
        ALERT: low + np.minimum(far, fast),
        JOINTLY_SAFE: high + near + slow,
        INDEPENDENTLY_SAFE: high + np.minimum(far, away / rule.fast_closing_mps),
    }


@dataclass
class Naming:
    """Outcome of the naming rule.

    Attributes:
        names: Level name of every cluster.
        ok: Every level was given to a cluster that passes its guard.
        missing: Levels no cluster could take.
        unguarded: Clusters whose name passes no guard (named by least violation).
        rule: The rule in plain words (:func:`rule_text`).
        passes: Per level, the clusters that pass its guard.
    """

    names: list[str]
    ok: bool
    missing: list[str]
    unguarded: list[int]
    rule: str
    passes: dict[str, list[int]] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """The ``naming`` block of ``clustering.json``: ``{ok, missing, rule, ...}``."""
        return {
            "ok": self.ok,
            "missing": list(self.missing),
            "rule": self.rule,
            "unguarded_clusters": list(self.unguarded),
            "passes": {k: list(v) for k, v in self.passes.items()},
        }


def name_clusters(centroids: np.ndarray, rule: NamingParams | None = None) -> Naming:
    """Name each cluster by the guarded rule in the module docstring.

    Args:
        centroids: (K, 5) cluster means of ``x, y, vx, vy, ttc`` (m, m/s, s).
        rule: Thresholds (``risk.naming``); None = the defaults.

    Returns:
        The names and whether every level found a cluster satisfying its guard.
    """
    c = np.asarray(centroids, dtype=float)
    if c.ndim != 2 or c.shape[1] != len(STATE_COLUMNS):
        raise ValueError(f"centroids must have shape (K, {len(STATE_COLUMNS)}), got {c.shape}")
    rule = rule if rule is not None else NamingParams()
    k = len(c)
    pref = _preferences(c, rule)
    passers: list[int | None] = list(np.flatnonzero(guards(c, rule)[DANGEROUS]).tolist())
    dangerous_candidates = passers or [None]
    best: tuple[float, dict[str, np.ndarray], np.ndarray, np.ndarray] | None = None
    for d in dangerous_candidates:
        mask = guards(c, rule, d)
        if d is not None:
            mask[DANGEROUS] = np.arange(k) == d
        cost = np.stack(
            [
                np.where(mask[level], pref[level] - _PRIORITY[level], _INFEASIBLE + pref[level])
                for level in ORDER
            ]
        )
        rows, cols = linear_sum_assignment(cost)
        total = float(cost[rows, cols].sum())
        if best is None or total < best[0]:
            best = (total, mask, rows, cols)
    assert best is not None
    _, ok_mask, rows, cols = best
    names = [""] * k
    missing = []
    for r, col in zip(rows, cols, strict=True):
        level = ORDER[r]
        if ok_mask[level][col]:
            names[col] = level
        else:
            missing.append(level)
    missing += [level for i, level in enumerate(ORDER) if i not in set(rows.tolist())]
    violation = _violation(c, rule)
    q = np.stack(
        [
            v / scale
            for v, scale in zip(
                _quantities(c).values(),
                (
                    rule.near_m,
                    rule.fast_closing_mps,
                    rule.slow_longitudinal_mps,
                    1.0,
                    rule.ttc_high_s,
                ),
                strict=True,
            )
        ],
        axis=1,
    )
    unguarded = []
    for cluster in range(k):
        if names[cluster]:
            continue
        feasible = [level for level in ORDER if ok_mask[level][cluster] and level in names]
        if feasible:
            names[cluster] = min(feasible, key=lambda lv: _distance(q, cluster, names.index(lv)))
        else:
            names[cluster] = min(ORDER, key=lambda lv: violation[lv][cluster])
            unguarded.append(cluster)
    missing = [level for level in ORDER if level in missing]
    return Naming(
        names=names,
        ok=not missing,
        missing=missing,
        unguarded=unguarded,
        rule=rule_text(rule),
        passes={level: np.flatnonzero(ok_mask[level]).tolist() for level in ORDER},
    )


def name_levels(centroids: np.ndarray, rule: NamingParams | None = None) -> list[str]:
    """The level name of every cluster (:func:`name_clusters` without the diagnostics)."""
    return name_clusters(centroids, rule).names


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
    rule: NamingParams | None = None,
) -> Alignment:
    """Match new clusters to reference clusters (Hungarian) and copy the reference names.

    Args:
        centroids: New centroids (K_new, d) in input units.
        reference: Reference centroids (K_ref, d) in input units.
        reference_names: Names of the reference clusters.
        scale: Per-feature scale (the reference's standard deviations); None = unit.
        rule: Naming thresholds for unmatched clusters (None = defaults).

    Returns:
        The alignment (names, mapping, centroid shifts).
    """
    new = np.asarray(centroids, dtype=float)
    ref = np.asarray(reference, dtype=float)
    s = np.ones(new.shape[1]) if scale is None else np.asarray(scale, dtype=float)
    cost = np.linalg.norm((new[:, None, :] - ref[None, :, :]) / s, axis=2)
    rows, cols = linear_sum_assignment(cost)
    names = name_levels(new, rule) if new.shape[1] == len(STATE_COLUMNS) else ["" for _ in new]
    mapping = {int(r): int(c) for r, c in zip(rows, cols, strict=True)}
    for r, c in mapping.items():
        names[r] = reference_names[c]
    shift = {r: float(cost[r, c]) for r, c in mapping.items()}
    return Alignment(names, mapping, shift, float(np.mean(list(shift.values()))))


def check_names(
    centroids: np.ndarray, names: list[str], rule: NamingParams | None = None
) -> list[str]:
    """Levels that no cluster *named* that level satisfies (guards of the rule).

    Used on aligned names too: an alignment that copies a reference name onto a cluster that
    no longer passes the level's guard does not make the level present.

    Args:
        centroids: (K, 5) centroids.
        names: Level name of every cluster.
        rule: Thresholds (None = defaults).

    Returns:
        The missing levels, in :data:`ORDER`.
    """
    c = np.asarray(centroids, dtype=float)
    rule = rule if rule is not None else NamingParams()
    absolute = guards(c, rule)
    named_dangerous = [i for i, n in enumerate(names) if n == DANGEROUS and absolute[DANGEROUS][i]]
    ok_mask = dict(absolute)
    for d in named_dangerous:  # Alert's relative guard, against a valid Dangerous cluster
        ok_mask[ALERT] = ok_mask[ALERT] | guards(c, rule, d)[ALERT]
    return [
        level
        for level in ORDER
        if not any(n == level and ok_mask[level][i] for i, n in enumerate(names))
    ]
