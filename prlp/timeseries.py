"""Causal derivatives of sampled signals: what a vehicle can compute when a sample arrives."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["hold_newest", "past_rate"]


def past_rate(values: ArrayLike, t: ArrayLike) -> np.ndarray:
    """Rate of change by backward differences: sample k >= 1 uses samples k−1 and k only.

    A vehicle knows a rate (its yaw rate from successive headings, its speed from successive
    positions) only once the newer sample has arrived, so a rate is not computed from a later
    sample (``np.gradient``'s central difference uses sample k+1 everywhere). The exception is
    the first sample, which has no past: it takes the first difference (a one-sample look-ahead
    at the very start of a recording).

    Args:
        values: Samples, shape ``(n,)``, n >= 2.
        t: Their strictly increasing times (s), shape ``(n,)``.

    Returns:
        Rates, shape ``(n,)``.
    """
    v, times = np.asarray(values, dtype=float), np.asarray(t, dtype=float)
    rate = np.diff(v) / np.diff(times)
    return np.r_[rate[:1], rate]


def hold_newest(grid: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The newest finite sample at or before each grid time (NaN before the first): causal.

    Interpolating would read the next sample after ``g``, up to one raw interval ahead.
    """
    ok = np.isfinite(values)
    if not ok.any():
        return np.full(len(grid), np.nan)
    t_ok, v_ok = t[ok], values[ok]
    newest = np.searchsorted(t_ok, grid + 1e-9, side="right") - 1
    return np.where(newest >= 0, v_ok[np.maximum(newest, 0)], np.nan)
