"""Speed measurement of the kernel study (Tables II/III): observations per second of a predictor.

The study's accuracy and kernel choice are :mod:`prlp.risk.training`; the evaluators whose speed
is measured are :mod:`prlp.risk.fast_svm` (and sklearn's ``SVC`` as the reference).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

__all__ = ["prediction_speed"]


def prediction_speed(
    predict: Callable[[np.ndarray], object],
    x: np.ndarray,
    rows: int,
    seed: int,
    repeats: int = 3,
) -> float:
    """Observations per second of ``predict(X)`` on ``rows`` rows, one BLAS thread, best of runs.

    Args:
        predict: Callable taking an (n, d) array.
        x: Source rows, resampled with replacement to ``rows``.
        rows: Rows per timed call.
        seed: Resampling seed.
        repeats: Timed calls; the fastest counts.

    Returns:
        Observations per second.
    """
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(seed)
    batch = x[rng.integers(0, len(x), size=rows)]
    best = float("inf")
    with threadpool_limits(limits=1):
        for _ in range(repeats):
            start = time.perf_counter()
            predict(batch)
            best = min(best, time.perf_counter() - start)
    return rows / best
