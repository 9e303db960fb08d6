"""Constant-velocity baseline (Schöller et al., 2020): extrapolate the last observed step."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from prlp.trajectory.windows import POSITION


def constant_velocity(last: np.ndarray, step: np.ndarray, t_pred: int) -> np.ndarray:
    """Positions ``last + k * step`` for ``k = 1..t_pred``.

    Args:
        last: ``(n, 2)`` last observed positions.
        step: ``(n, 2)`` last observed displacement per frame.
        t_pred: Horizon (frames).

    Returns:
        ``(n, t_pred, 2)`` extrapolated positions.
    """
    k = np.arange(1, t_pred + 1, dtype=np.float64)[None, :, None]
    return last[:, None, :] + k * step[:, None, :]


def last_step(histories: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Last position and last displacement of each history (``(n, 2)`` each).

    Raises:
        ValueError: A history has fewer than two rows or fewer than two columns.
    """
    if len(histories) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    last = np.empty((len(histories), 2))
    prev = np.empty((len(histories), 2))
    for i, h in enumerate(histories):
        h = np.asarray(h, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"history {i} has shape {h.shape}; need (t >= 2, c >= 2)")
        last[i] = h[-1, :2]
        prev[i] = h[-2, :2]
    return last, last - prev


class ConstantVelocityPredictor:
    """Predict that a pedestrian keeps its last observed relative velocity.

    Nothing is learned; :meth:`fit` exists for the common estimator interface.

    Args:
        t_pred: Prediction horizon (frames).
        fps: Frame rate of the histories (Hz); informational, the step is per frame.
        input_columns: Columns of each history row; ``x, y`` must come first.
    """

    def __init__(
        self, t_pred: int = 5, fps: float = 6.5, input_columns: tuple[str, ...] = POSITION
    ) -> None:
        if tuple(input_columns[:2]) != POSITION:
            raise ValueError(f"input_columns must start with x, y (got {input_columns})")
        self.t_pred = int(t_pred)
        self.fps = float(fps)
        self.input_columns = tuple(input_columns)
        self.audit: dict[str, Any] | None = None  # study figures when served (persistence)

    def fit(self, *_: object, **__: object) -> ConstantVelocityPredictor:
        """No-op (the baseline has no parameters); returns self."""
        return self

    def predict(self, histories: Sequence[np.ndarray]) -> np.ndarray:
        """Future positions ``(n, t_pred, 2)`` from histories ``(t_i >= 2, c)``."""
        last, step = last_step(histories)
        return constant_velocity(last, step, self.t_pred)

    def __repr__(self) -> str:
        return f"ConstantVelocityPredictor(t_pred={self.t_pred}, fps={self.fps})"
