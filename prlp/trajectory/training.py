"""Training of the LSTM predictor: normalisation statistics, the MSE loop (eq. 10), determinism."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np
import pandas as pd
import torch

from prlp.config import TrajectoryParams
from prlp.errors import InputError
from prlp.trajectory.lstm import LSTMPredictor, TrajectoryNet, reference, step_features
from prlp.trajectory.windows import Windows, infer_fps, input_columns, make_windows, track_arrays

# The params keys training reads: the model records exactly these (the study-only keys would make
# the model's bytes depend on settings that do not change it).
TRAINING_KEYS = (
    "min_obs",
    "max_obs",
    "hidden_size",
    "num_layers",
    "target",
    "extra_inputs",
    "absolute_position",
    "ensemble",
    "epochs",
    "min_steps",
    "batch_size",
    "learning_rate",
    "weight_decay",
    "threads",
)


@contextlib.contextmanager
def deterministic(threads: int) -> Iterator[None]:
    """Run torch with ``threads`` intra-op threads and deterministic algorithms, then restore."""
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)


def feature_windows(
    features: pd.DataFrame, params: TrajectoryParams, t_pred: int
) -> tuple[Windows, float, tuple[str, ...]]:
    """Windows of a features table for horizon ``t_pred``, its frame rate and input columns."""
    columns = input_columns(params.extra_inputs)
    fps = infer_fps(features)
    groups, arrays = track_arrays(features, columns, fps, params.group_by)
    windows = make_windows(groups, arrays, t_pred, params.min_obs, params.max_obs)
    if len(windows) == 0:
        raise InputError(
            f"no track is long enough for a window of {params.min_obs} observed + {t_pred} "
            "predicted frames"
        )
    return windows, fps, columns


def fit_lstm(
    features: pd.DataFrame,
    params: TrajectoryParams,
    seed: int,
    t_pred: int | None = None,
    progress: bool = False,
) -> LSTMPredictor:
    """Train the LSTM predictor on every window of a features table.

    Args:
        features: Features table (``prlp.schema.FEATURES``).
        params: The ``trajectory`` section of params.yaml.
        seed: Random seed (same seed, same data, same threads → bit-identical model).
        t_pred: Horizon (frames); ``params.t_pred`` when None.
        progress: Show a rich progress bar over epochs.

    Returns:
        The trained predictor.
    """
    t_pred = t_pred or params.t_pred
    windows, fps, columns = feature_windows(features, params, t_pred)
    return fit_windows(windows, params, seed, fps=fps, columns=columns, progress=progress)


def fit_windows(
    windows: Windows,
    params: TrajectoryParams,
    seed: int,
    *,
    fps: float,
    columns: tuple[str, ...],
    progress: bool = False,
) -> LSTMPredictor:
    """Train on prepared windows (their future length is the model's horizon).

    ``params.ensemble`` networks are trained with seeds ``seed, seed + 1, ...`` and averaged.
    """
    t_pred = windows.future.shape[1]
    feats = step_features(windows.history, windows.lengths, params.absolute_position)
    valid = feats[:, :, -1] > 0
    in_mean = feats[valid].mean(axis=0)
    in_std = np.maximum(feats[valid].std(axis=0), 1e-6)
    in_mean[-1], in_std[-1] = 0.0, 1.0  # the validity flag stays 0/1
    residual = windows.future - reference(params.target, windows.history, t_pred)
    out_mean = residual.reshape(-1, 2).mean(axis=0)
    out_std = max(float(residual.std()), 1e-6)
    x = torch.from_numpy(((feats - in_mean) / in_std).astype(np.float32))
    y = torch.from_numpy(((residual - out_mean) / out_std).astype(np.float32))
    nets = []
    with (
        deterministic(params.threads),
        _progress(progress, training_epochs(len(x), params) * params.ensemble, t_pred) as tick,
    ):
        for member in range(params.ensemble):
            torch.manual_seed(seed + member)
            net = TrajectoryNet(feats.shape[2], params.hidden_size, params.num_layers, t_pred)
            net.in_mean.copy_(torch.from_numpy(in_mean))
            net.in_std.copy_(torch.from_numpy(in_std))
            net.out_mean.copy_(torch.from_numpy(out_mean))
            net.out_std.fill_(out_std)
            _train(net, x, y, params, seed + member, tick)
            nets.append(net)
    return LSTMPredictor(
        nets,
        t_pred=t_pred,
        input_columns=columns,
        fps=fps,
        max_obs=params.max_obs,
        target=params.target,
        absolute_position=params.absolute_position,
        config={key: getattr(params, key) for key in TRAINING_KEYS} | {"t_pred": t_pred},
    )


def _train(
    net: TrajectoryNet,
    x: torch.Tensor,
    y: torch.Tensor,
    params: TrajectoryParams,
    seed: int,
    tick: Callable[[], None],
) -> None:
    """Adam on the MSE (eq. 10) with a cosine learning-rate decay and gradient clipping."""
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(
        net.parameters(), lr=params.learning_rate, weight_decay=params.weight_decay
    )
    n = len(x)
    batches = max(1, -(-n // params.batch_size))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=params.epochs * batches)
    net.train()
    for _ in range(params.epochs):
        order = torch.randperm(n, generator=gen)
        for b in range(batches):
            idx = order[b * params.batch_size : (b + 1) * params.batch_size]
            opt.zero_grad(set_to_none=True)
            loss = torch.nn.functional.mse_loss(net(x[idx]), y[idx])
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
        tick()
    net.eval()


def training_epochs(n_windows: int, params: TrajectoryParams) -> int:
    """Epochs of a training run: ``params.epochs``, raised to reach ``params.min_steps`` steps."""
    batches = max(1, -(-n_windows // params.batch_size))
    return max(params.epochs, -(-params.min_steps // batches))


@contextlib.contextmanager
def _progress(enabled: bool, total: int, t_pred: int) -> Iterator[Callable[[], None]]:
    """A rich progress bar over training epochs, or a no-op."""
    if not enabled:
        yield lambda: None
        return
    from rich.progress import Progress

    with Progress(transient=False) as bar:
        task = bar.add_task(f"training LSTM (T_pred={t_pred})", total=total)
        yield lambda: bar.advance(task)
