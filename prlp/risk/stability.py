"""Cluster stability over bootstrap resamples of scenes (``stability`` of ``clusters.json``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.metrics import adjusted_rand_score

from prlp.config import ClusteringParams, NamingParams
from prlp.risk.clustering import cluster_means
from prlp.risk.level_model import fit_level_model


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
    ref_means = cluster_means(states, reference_labels, k, empty=np.nan)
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
