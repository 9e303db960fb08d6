"""The LSTM trajectory network (paper section 2.2) and its predictor wrapper.

Network: sequence input → LSTM → fully connected → ``T_pred × 2`` (paper eqs. 5–11). What differs
from a literal reading of the paper, and why (measured in ``benchmarks/bench_trajectory.py``):

* **Inputs** are built per observed step ``j`` from the history: the position relative to the last
  observed point (translation normalisation) and the step displacement ``p_j − p_{j−1}`` (eqs. 2–3
  times Δt); the absolute vehicle-frame position only with ``absolute_position`` (it helps inside
  one dataset but hurts on other recordings: trained on VCI-DUT, LSTM/CV ADE at T=5 on KITTI 1.14
  with it, 0.98 without; on VCI-CITR 0.97 vs 0.81); ego speed and yaw rate with
  ``extra_inputs`` (missing values → 0). Every channel is
  standardised with the training set's mean and standard deviation. Histories shorter than
  ``max_obs`` are padded at the front and flagged by a validity channel, so one unpacked LSTM
  call serves a whole batch (packed sequences measured 1.2–1.8× slower to train).
* **Target** (``trajectory.target``): ``absolute`` positions (the paper), the ``offset`` from the
  last observed point, or the ``residual_cv`` over the constant-velocity extrapolation (default).
  The network output is scaled by the training targets' standard deviation, so the loss stays the
  paper's MSE in metres (eq. 10) up to a constant. The output layer starts at zero, so an
  untrained ``residual_cv`` network *is* the constant-velocity baseline and training only has to
  learn corrections; this is what makes the LSTM beat the baseline on a few dozen tracks
  (KITTI, ADE at T_pred = 5, absolute_position on, constant velocity 0.078 m: residual_cv 0.055 m,
  offset 0.160 m, absolute 0.467 m with the same budget; track folds, paper view).
* **Frame** (``trajectory.frame``): ``ego`` moves the history into the vehicle frame of the last
  observation and maps the prediction back with the ego motion extrapolated
  (:mod:`prlp.trajectory.ego`); ``auto`` picks it when its constant-velocity reference fits the
  training windows better. Under the runtime view with scene folds the ego-compensated constant
  velocity alone is 0.83× relative constant velocity on KITTI (turning city traffic, OXTS yaw
  rate) but 1.09× on VCI-DUT (drone-derived yaw rate is noisy), hence ``auto``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from prlp.trajectory.baseline import constant_velocity
from prlp.trajectory.ego import (
    FRAMES,
    compensate_history,
    from_pose_frame,
    future_poses,
    last_ego,
)

EGO_COLUMNS = ("ego_speed", "ego_yaw_rate")
TARGETS = ("absolute", "offset", "residual_cv")


def step_features(
    history: np.ndarray, lengths: np.ndarray, absolute_position: bool = False
) -> np.ndarray:
    """Network inputs of right-aligned padded histories, one row per observed step.

    Args:
        history: ``(n, L, c)`` rows, valid rows at the end, padding repeating the oldest valid row;
            columns 0–1 are ``x, y``, the rest extra inputs.
        lengths: ``(n,)`` valid rows per history (>= 2).
        absolute_position: Also feed the absolute vehicle-frame position.

    Returns:
        ``(n, L − 1, f)`` features of the steps ``j − 1 → j``: position relative to the last
        observed point, step displacement, [absolute position,] extra inputs, and a validity
        flag (0 on padding steps, which come first so the last LSTM state is the last real step).
    """
    pos = history[:, :, :2]
    rel = pos - pos[:, -1:, :]
    step = np.diff(pos, axis=1)
    width = step.shape[1]
    valid = (np.arange(width)[None, :] >= (width - (lengths - 1))[:, None]).astype(np.float64)
    parts = [rel[:, 1:], step, *([pos[:, 1:]] if absolute_position else [])]
    return np.concatenate([*parts, history[:, 1:, 2:], valid[:, :, None]], axis=2)


def reference(target: str, history: np.ndarray, t_pred: int) -> np.ndarray:
    """What the network's output is added to: 0, the last point, or constant velocity.

    Args:
        target: ``absolute``, ``offset`` or ``residual_cv``.
        history: ``(n, L, c)`` right-aligned histories (at least two valid rows each).
        t_pred: Horizon (frames).

    Returns:
        ``(n, t_pred, 2)`` reference positions.
    """
    last = history[:, -1, :2]
    if target == "absolute":
        return np.zeros((len(history), t_pred, 2))
    if target == "offset":
        return np.repeat(last[:, None, :], t_pred, axis=1)
    return constant_velocity(last, last - history[:, -2, :2], t_pred)


def pad_histories(
    histories: Sequence[np.ndarray], max_obs: int, channels: int
) -> tuple[np.ndarray, np.ndarray]:
    """Right-align the last ``max_obs`` rows of each history into ``(n, max_obs, channels)``.

    Raises:
        ValueError: A history has fewer than two rows or the wrong number of columns.
    """
    recent = []
    for i, h in enumerate(histories):
        h = np.asarray(h, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] != channels:
            raise ValueError(f"history {i} has shape {h.shape}; need (t >= 2, {channels})")
        recent.append(h[-max_obs:])
    if not recent:
        return np.empty((0, max_obs, channels)), np.empty(0, dtype=np.int64)
    lengths = np.array([len(h) for h in recent], dtype=np.int64)
    # one gather from all rows: padding row j of history i repeats its oldest row
    start = np.cumsum(lengths) - lengths
    pad = max_obs - lengths
    source = start[:, None] + np.maximum(np.arange(max_obs)[None, :] - pad[:, None], 0)
    out = np.concatenate(recent).take(source, axis=0)
    np.nan_to_num(out[:, :, 2:], copy=False)  # missing ego speed / yaw rate
    return out, lengths


class TrajectoryNet(nn.Module):
    """LSTM encoder + linear head with fixed input/output normalisation buffers.

    Args:
        n_inputs: Step-feature channels.
        hidden_size: LSTM hidden units.
        num_layers: Stacked LSTM layers.
        t_pred: Output horizon (frames).
    """

    in_mean: torch.Tensor  # buffers (register_buffer), typed for the checker
    in_std: torch.Tensor
    out_mean: torch.Tensor
    out_std: torch.Tensor

    def __init__(self, n_inputs: int, hidden_size: int, num_layers: int, t_pred: int) -> None:
        super().__init__()
        self.t_pred = t_pred
        self.lstm = nn.LSTM(n_inputs, hidden_size, num_layers=num_layers, batch_first=True)
        self.head = nn.Linear(hidden_size, t_pred * 2)
        nn.init.zeros_(self.head.weight)  # start from the reference (e.g. constant velocity)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("in_mean", torch.zeros(n_inputs, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(n_inputs, dtype=torch.float64))
        self.register_buffer("out_mean", torch.zeros(2, dtype=torch.float64))
        self.register_buffer("out_std", torch.ones(1, dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised outputs ``(n, t_pred, 2)`` from standardised step features."""
        _, (h, _) = self.lstm(x)
        return self.head(h[-1]).view(-1, self.t_pred, 2)

    def infer(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` for inference, bit for bit, without the modules' per-call overhead.

        Calls the one ATen LSTM kernel ``nn.LSTM`` dispatches to (zero initial state, the
        module's weights in its order) and the head's linear map directly: the module wrappers
        (input checks, hooks, state allocation) cost as much as the recurrence itself for the
        20 short histories of one online frame (``benchmarks/bench_online.py``). Run it under
        ``torch.inference_mode``.
        """
        lstm = self.lstm
        h0 = torch.zeros(lstm.num_layers, x.shape[0], lstm.hidden_size, dtype=x.dtype)
        weights: list[torch.Tensor] = [w for layer in lstm.all_weights for w in layer]
        _, h, _ = torch.lstm(
            x, (h0, h0), weights, lstm.bias, lstm.num_layers, 0.0, False, False, True
        )
        return nn.functional.linear(h[-1], self.head.weight, self.head.bias).view(
            -1, self.t_pred, 2
        )


class LSTMPredictor:
    """A trained LSTM trajectory predictor with the common predictor interface.

    Build it with :func:`prlp.trajectory.fit_lstm` or :func:`prlp.trajectory.load_model`.

    Attributes:
        t_pred: Prediction horizon (frames).
        input_columns: Feature-table columns of each history row (``x, y`` first).
        fps: Frame rate the model was trained at (Hz).
        max_obs: Most recent history rows the network reads.
        target: What the network regresses (see module docstring).
        absolute_position: Whether the network also reads absolute positions.
        nets_: The torch networks (an ensemble when more than one; outputs are averaged).
        audit: The study figures on which this model was chosen to be served (None: unaudited).
        frame: ``vehicle`` (histories as given) or ``ego`` (histories moved into the vehicle
            frame of the last observation and predictions mapped back with the extrapolated
            ego motion: :mod:`prlp.trajectory.ego`).
    """

    def __init__(
        self,
        nets: Sequence[TrajectoryNet],
        *,
        t_pred: int,
        input_columns: tuple[str, ...],
        fps: float,
        max_obs: int,
        target: str,
        absolute_position: bool = False,
        config: dict[str, Any] | None = None,
        audit: dict[str, Any] | None = None,
        frame: str = "vehicle",
    ) -> None:
        if target not in TARGETS:
            raise ValueError(f"unknown target {target!r}; expected one of {TARGETS}")
        if frame not in FRAMES:
            raise ValueError(f"unknown frame {frame!r}; expected one of {FRAMES}")
        if frame == "ego" and not set(EGO_COLUMNS) <= set(input_columns):
            raise ValueError(f"frame 'ego' needs input columns {EGO_COLUMNS}")
        if not nets:
            raise ValueError("need at least one network")
        self.nets_ = [net.eval() for net in nets]
        self.t_pred = int(t_pred)
        self.input_columns = tuple(input_columns)
        self.fps = float(fps)
        self.max_obs = int(max_obs)
        self.target = target
        self.absolute_position = bool(absolute_position)
        self.config = dict(config or {})
        self.audit = audit
        self.frame = frame

    def predict(self, histories: Sequence[np.ndarray]) -> np.ndarray:
        """Future positions ``(n, t_pred, 2)`` from histories ``(t_i >= 2, len(input_columns))``."""
        if len(histories) == 0:
            return np.zeros((0, self.t_pred, 2))
        history, lengths = pad_histories(histories, self.max_obs, len(self.input_columns))
        return self.predict_padded(history, lengths)

    def predict_padded(self, history: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """:meth:`predict` on right-aligned padded histories (the window format)."""
        if self.frame == "ego":
            speed, yaw = (self.input_columns.index(c) for c in EGO_COLUMNS)
            dt = 1.0 / self.fps
            moved = compensate_history(history, lengths, speed, yaw, dt)
            v, w = last_ego(history, speed, yaw)
            return from_pose_frame(
                self._predict_frame(moved, lengths), future_poses(v, w, self.t_pred, dt)
            )
        return self._predict_frame(history, lengths)

    def _predict_frame(self, history: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Positions in the frame of ``history`` (the network's own frame)."""
        x = self.inputs(history, lengths)
        with torch.inference_mode():
            outs = [net.infer(x) for net in self.nets_]
            # one net: (0 + out) / 1 == out bit for bit, so skip the two tensor ops
            out = outs[0] if len(outs) == 1 else cast(torch.Tensor, sum(outs)) / len(outs)
        return self.decode(out.double().numpy(), history)

    def inputs(self, history: np.ndarray, lengths: np.ndarray) -> torch.Tensor:
        """Standardised float32 step features for the network."""
        feats = step_features(history, lengths, self.absolute_position)
        np.subtract(feats, self.nets_[0].in_mean.numpy(), out=feats)
        np.divide(feats, self.nets_[0].in_std.numpy(), out=feats)
        return torch.from_numpy(feats.astype(np.float32))

    def decode(self, out: np.ndarray, history: np.ndarray) -> np.ndarray:
        """Positions from normalised network outputs."""
        mean = self.nets_[0].out_mean.numpy()
        std = self.nets_[0].out_std.numpy()
        return reference(self.target, history, self.t_pred) + out * std + mean

    def __repr__(self) -> str:
        return (
            f"LSTMPredictor(t_pred={self.t_pred}, target={self.target!r}, frame={self.frame!r}, "
            f"input_columns={self.input_columns}, fps={self.fps}, ensemble={len(self.nets_)})"
        )
