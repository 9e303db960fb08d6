"""Small, fast risk-stage parameters shared by the end-to-end evaluation tests."""

from __future__ import annotations

from typing import Any

from prlp.config import ClassifierParams, ClusteringParams, Params

FOUR_LEVELS = ClusteringParams(k_min=4, k_max=4, method="kpca_kmc", stability_resamples=0)
"""K = 4 by KPCA-KMC, no stability resamples: the clustering the evaluation tests refit."""


def small_risk_params(trajectory: dict[str, Any] | None = None, **risk: Any) -> Params:
    """Params with 3 scene folds, one linear kernel and :data:`FOUR_LEVELS` (``risk`` overrides)."""
    section: dict[str, Any] = {
        "folds": 3,
        "repeats": 1,
        "bootstrap": 20,
        "clustering": FOUR_LEVELS,
        "classifier": ClassifierParams(folds=3, kernels=["linear"]),
    }
    return Params(trajectory=trajectory or {}, risk={**section, **risk})
