"""Training of the LSTM predictor: normalisation statistics, the MSE loop (eq. 10), determinism."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from prlp.config import TrajectoryParams
from prlp.errors import InputError, located
from prlp.history import segments
from prlp.trajectory.ego import compensate_history, future_poses, last_ego, to_pose_frame
from prlp.trajectory.lstm import (
    EGO_COLUMNS,
    LSTMPredictor,
    TrajectoryNet,
    reference,
    step_features,
)
from prlp.trajectory.windows import Windows, build_windows, infer_fps, input_columns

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
    "mirror",
    "validation_share",
    "frame",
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
    features: pd.DataFrame,
    params: TrajectoryParams,
    t_pred: int,
    view: str = "runtime",
    source: str | Path | None = None,
) -> tuple[Windows, float, tuple[str, ...]]:
    """Windows of a features table for horizon ``t_pred``, its frame rate and input columns.

    Built by :func:`prlp.trajectory.windows.build_windows` (the shared history builder) with
    inputs from ``view`` (``runtime``: causal columns; ``paper``: whole-track LOWESS) and
    groups ``params.group_by``.

    Raises:
        InputError: No track is long enough for one window (the message names ``source``).
    """
    columns = input_columns(params.extra_inputs or params.frame != "vehicle")
    fps = infer_fps(features)
    windows = build_windows(
        features, columns, t_pred, params.min_obs, params.max_obs,
        view=view, group_by=params.group_by, fps=fps,
    )  # fmt: skip
    if len(windows) == 0:
        raise InputError(
            located(
                source,
                f"no track is long enough for a window of {params.min_obs} observed + {t_pred} "
                "predicted frames",
            )
        )
    return windows, fps, columns


def tracks_with_windows(features: pd.DataFrame, fps: float, min_obs: int, t_pred: int) -> int:
    """Pedestrian tracks (ids without a ``#k`` split suffix) with at least one full window.

    A track has a window when one of its gap-free segments (:func:`prlp.history.segments`)
    holds ``min_obs + t_pred`` rows.
    """
    df, seg = segments(features[["track_id", "t"]], fps)
    sizes = pd.Series(seg).value_counts()
    long_segments = sizes.index[sizes.to_numpy() >= min_obs + t_pred]
    ids = df["track_id"].astype(str).to_numpy()[np.isin(seg, long_segments)]
    return len({i.split("#", 1)[0] for i in ids})


def require_data(
    windows: Windows,
    n_tracks: int,
    params: TrajectoryParams,
    source: str | Path | None = None,
) -> None:
    """Refuse to train on too little data (issue 17 item 6), with a one-line error.

    Training needs at least ``params.folds`` pedestrian tracks with a full window (a model that
    could not even be cross-validated is not served) and at least ``params.min_windows`` windows.

    Raises:
        InputError: Too few tracks or windows; the message names ``source``.
    """
    if n_tracks < params.folds:
        raise InputError(
            located(
                source,
                f"only {n_tracks} track(s) with a full window; training needs at least "
                f"{params.folds} (trajectory.folds)",
            )
        )
    if len(windows) < params.min_windows:
        raise InputError(
            located(
                source,
                f"only {len(windows)} window(s) of {params.min_obs} observed + "
                f"{windows.future.shape[1]} predicted frames; training needs at least "
                f"{params.min_windows} (trajectory.min_windows)",
            )
        )


def fit_lstm(
    features: pd.DataFrame,
    params: TrajectoryParams,
    seed: int,
    t_pred: int | None = None,
    progress: bool = False,
    view: str = "runtime",
    source: str | Path | None = None,
) -> LSTMPredictor:
    """Train the LSTM predictor on every window of a features table.

    Args:
        features: Features table (``prlp.schema.FEATURES``).
        params: The ``trajectory`` section of params.yaml.
        seed: Random seed (same seed, same data, same threads → bit-identical model).
        t_pred: Horizon (frames); ``params.t_pred`` when None.
        progress: Show a rich progress bar over epochs.
        view: Inputs from the ``runtime`` (causal, served) or ``paper`` view.
        source: The features file, named in errors.

    Returns:
        The trained predictor.

    Raises:
        InputError: Fewer tracks with a full window than ``params.folds`` or fewer windows
            than ``params.min_windows``.
    """
    t_pred = t_pred or params.t_pred
    windows, fps, columns = feature_windows(features, params, t_pred, view, source)
    n_tracks = tracks_with_windows(features, fps, params.min_obs, t_pred)
    require_data(windows, n_tracks, params, source)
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

    * ``params.ensemble`` networks are trained with seeds ``seed, seed + 1, ...`` and averaged.
    * ``params.frame``: ``vehicle``, ``ego`` (:func:`ego_windows`) or ``auto``
      (:func:`choose_frame`, decided on these training windows).
    * ``params.mirror``: every window is also used mirrored left/right (``y``, yaw rate negated).
    * ``params.validation_share > 0``: each member holds out that share of the training *groups*
      (scenes by default; a different seeded draw per member) and keeps the weights of the
      epoch with the lowest held-out loss, the untrained network (the reference: constant
      velocity for ``residual_cv``) included, so a member that only overfits the training
      scenes stays at the baseline.
    """
    t_pred = windows.future.shape[1]
    frame = choose_frame(windows, columns, fps) if params.frame == "auto" else params.frame
    if params.mirror:
        windows = mirrored(windows, columns)
    if frame == "ego":
        windows = ego_windows(windows, columns, fps)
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
            fit, held = validation_split(windows.groups, params.validation_share, seed + member)
            _train(net, x, y, params, seed + member, tick, fit, held)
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
        frame=frame,
    )


def choose_frame(windows: Windows, columns: Sequence[str], fps: float) -> str:
    """``frame: auto``: the frame whose constant-velocity reference fits the training windows best.

    The reference has no parameters, so scoring it on the training windows is not fitting: the
    choice (``vehicle`` when ego speed / yaw rate are too noisy to help, ``ego`` otherwise) is
    made on the training data only, never on the test folds.
    """
    t_pred = windows.future.shape[1]
    plain = reference("residual_cv", windows.history, t_pred)
    moved = ego_windows(windows, columns, fps)
    ego = reference("residual_cv", moved.history, t_pred)
    error_plain = float(np.linalg.norm(plain - windows.future, axis=-1).mean())
    error_ego = float(np.linalg.norm(ego - moved.future, axis=-1).mean())
    return "ego" if error_ego < error_plain else "vehicle"


def ego_windows(windows: Windows, columns: Sequence[str], fps: float) -> Windows:
    """Windows in the ego-compensated frame of their last observation (:mod:`.ego`).

    Histories move by the rows' own ego motion; the true future moves by the ego motion the
    predictor will assume (constant speed and yaw rate from the last row), so that mapping a
    prediction back (:meth:`LSTMPredictor.predict_padded`) inverts exactly this transform.
    """
    speed, yaw = (list(columns).index(c) for c in EGO_COLUMNS)
    dt = 1.0 / fps
    moved = compensate_history(windows.history, windows.lengths, speed, yaw, dt)
    v, w = last_ego(windows.history, speed, yaw)
    future = to_pose_frame(windows.future, future_poses(v, w, windows.future.shape[1], dt))
    return Windows(moved, windows.lengths, future, windows.groups)


def mirrored(windows: Windows, columns: Sequence[str]) -> Windows:
    """The windows followed by their left/right mirror images (``y``, yaw rate negated)."""
    flip = np.ones(windows.history.shape[2])
    flip[1] = -1.0
    if "ego_yaw_rate" in columns:
        flip[list(columns).index("ego_yaw_rate")] = -1.0
    return Windows(
        np.concatenate([windows.history, windows.history * flip]),
        np.concatenate([windows.lengths, windows.lengths]),
        np.concatenate([windows.future, windows.future * np.array([1.0, -1.0])]),
        np.concatenate([windows.groups, windows.groups]),
    )


def validation_split(
    groups: np.ndarray, share: float, seed: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """Training and held-out window indices, holding out ``share`` of the groups (seeded).

    Returns:
        ``(fit, held)``; ``held`` is None (train on everything) when ``share`` is 0 or there
        are fewer than two groups.
    """
    everything = np.arange(len(groups))
    labels = np.asarray(groups).astype(str)
    unique = np.unique(labels)
    if share <= 0 or len(unique) < 2:
        return everything, None
    n_held = min(len(unique) - 1, max(1, round(share * len(unique))))
    held_groups = np.random.default_rng(seed).permutation(unique)[:n_held]
    held = np.isin(labels, held_groups)
    return everything[~held], everything[held]


def _train(
    net: TrajectoryNet,
    x: torch.Tensor,
    y: torch.Tensor,
    params: TrajectoryParams,
    seed: int,
    tick: Callable[[], None],
    fit: np.ndarray | None = None,
    held: np.ndarray | None = None,
) -> None:
    """Adam on the MSE (eq. 10) with a cosine learning-rate decay and gradient clipping.

    Runs :func:`training_epochs` epochs: ``params.epochs``, or more when that is fewer than
    ``params.min_steps`` gradient steps. With ``held`` rows, the weights of the epoch (0 = the
    untrained network) with the lowest MSE on them are kept.
    """
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(
        net.parameters(), lr=params.learning_rate, weight_decay=params.weight_decay
    )
    x_val = y_val = None
    if held is not None and fit is not None:
        x_val, y_val = x[torch.from_numpy(held)], y[torch.from_numpy(held)]
        x, y = x[torch.from_numpy(fit)], y[torch.from_numpy(fit)]
    n = len(x)
    batches = max(1, -(-n // params.batch_size))
    epochs = training_epochs(n, params)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs * batches)
    best_loss, best_state = float("inf"), None
    if x_val is not None:
        best_loss, best_state = _held_loss(net, x_val, y_val), copy.deepcopy(net.state_dict())
    net.train()
    for _ in range(epochs):
        order = torch.randperm(n, generator=gen)
        for b in range(batches):
            idx = order[b * params.batch_size : (b + 1) * params.batch_size]
            opt.zero_grad(set_to_none=True)
            loss = torch.nn.functional.mse_loss(net(x[idx]), y[idx])
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
        if x_val is not None:
            loss_val = _held_loss(net, x_val, y_val)
            if loss_val < best_loss:
                best_loss, best_state = loss_val, copy.deepcopy(net.state_dict())
            net.train()
        tick()
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()


def _held_loss(net: TrajectoryNet, x: torch.Tensor, y: torch.Tensor | None) -> float:
    """MSE of ``net`` on held-out rows (eval mode, no gradients)."""
    if y is None:
        raise ValueError("held-out targets are required")
    net.eval()
    with torch.inference_mode():
        return float(torch.nn.functional.mse_loss(net(x), y))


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
