"""Observation/prediction windows over feature tracks (training and the ADE study).

A window is an observed state of :func:`prlp.history.build_histories` (the one history builder
shared with evaluation and serving: segments cut at gaps, ``min_obs``, ``max_obs``, view) whose
next ``t_pred`` frames lie in its segment: it observes the most recent ``max_obs`` rows up to
``t`` (shorter histories are padded and carry their length) and predicts the ``t_pred``
positions ``t+1..t+t_pred`` (paper section 3.2: "t begins at the 4th frame and ends at the
penultimate T_pred-th frame"). Inputs come from the chosen view (``runtime``: causal columns;
``paper``: whole-track LOWESS); the future is always the whole-track ``x, y``. The group of a
window is its cross-validation group (:func:`prlp.protocol.scene_groups`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from prlp.history import build_histories, infer_fps
from prlp.protocol import scene_groups

POSITION = ("x", "y")
EXTRA_INPUTS = ("ego_speed", "ego_yaw_rate")

__all__ = ["EXTRA_INPUTS", "POSITION", "Windows", "build_windows", "infer_fps", "input_columns"]


def input_columns(extra_inputs: bool) -> tuple[str, ...]:
    """Model input columns of each history row: ``x, y`` (+ ego speed / yaw rate)."""
    return POSITION + EXTRA_INPUTS if extra_inputs else POSITION


@dataclass(frozen=True)
class Windows:
    """A batch of prediction windows.

    Attributes:
        history: ``(n, max_obs, c)`` observed rows, oldest first, valid rows at the *end*
            (``history[i, -lengths[i]:]``); padding rows repeat the oldest valid row.
        lengths: ``(n,)`` number of valid history rows (``min_obs..max_obs``).
        future: ``(n, t_pred, 2)`` true future ``x, y``.
        groups: ``(n,)`` cross-validation group of each window (scene or track).
    """

    history: np.ndarray
    lengths: np.ndarray
    future: np.ndarray
    groups: np.ndarray

    def __len__(self) -> int:
        return len(self.lengths)

    def take(self, index: np.ndarray) -> Windows:
        """The windows at ``index`` (integer positions)."""
        return Windows(
            self.history[index], self.lengths[index], self.future[index], self.groups[index]
        )

    def horizon(self, t_pred: int) -> Windows:
        """The same windows with the future cut to the first ``t_pred`` steps."""
        return Windows(self.history, self.lengths, self.future[:, :t_pred], self.groups)

    def histories(self) -> list[np.ndarray]:
        """The histories as a list of unpadded ``(t_i, c)`` arrays (the predictor input)."""
        return [h[-n:] for h, n in zip(self.history, self.lengths, strict=True)]


def build_windows(
    features: pd.DataFrame,
    columns: Sequence[str],
    t_pred: int,
    min_obs: int,
    max_obs: int,
    *,
    view: str = "runtime",
    group_by: str = "scene",
    fps: float | None = None,
) -> Windows:
    """All windows of a features table for horizon ``t_pred``, in track then time order.

    Args:
        features: Features table (``prlp.schema.FEATURES``; ``scene`` needed for scene groups).
        columns: Model input columns (canonical names, ``x, y`` first).
        t_pred: Prediction horizon (frames).
        min_obs: Observed frames of the first window of a segment (paper: 4).
        max_obs: Most recent frames kept as history.
        view: ``runtime`` (causal inputs) or ``paper`` (whole-track LOWESS inputs).
        group_by: Cross-validation group of a window: ``scene`` or ``track``.
        fps: Frame rate; inferred when None.

    Returns:
        The windows (possibly empty).
    """
    hist = build_histories(
        features, columns, min_obs=min_obs, max_obs=max_obs, view=view, fps=fps
    ).complete(t_pred)
    history, lengths = hist.padded()
    # Groups of the whole table (not of the windows alone), so every horizon's windows of one
    # table get the same labels and a fold's test groups select the same rows at every T.
    groups = scene_groups(hist.table, group_by)[hist.origin]
    return Windows(history, lengths.astype(np.int64), hist.future(t_pred), groups)
