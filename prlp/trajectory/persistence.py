"""Saving and loading the served trajectory model without pickle: one torch file + JSON sidecar.

The file loads with ``torch.load(path, weights_only=True)``: it holds only tensors and plain
containers. A JSON sidecar (``<path>.json``) repeats the config for humans and tools. Both are
byte-identical for the same model (DVC compares hashes).

The file holds the model the platform serves (:func:`prlp.trajectory.study.choose_served`): an
LSTM (format ``prlp.trajectory.lstm/1``: config + state dicts) or, when the audit folds found
the LSTM no better than the baseline, constant velocity (format ``prlp.trajectory.cv/1``: config
only). Its config records ``served`` (``"lstm"`` / ``"cv"``) and ``audit`` (the study figures the
choice was made on, or None when the model was trained without a study), and
:func:`load_model` returns the matching predictor.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from prlp.errors import InputError, located
from prlp.io import atomic_path, write_json
from prlp.trajectory.baseline import ConstantVelocityPredictor
from prlp.trajectory.lstm import LSTMPredictor, TrajectoryNet

FORMAT = "prlp.trajectory.lstm/1"
CV_FORMAT = "prlp.trajectory.cv/1"


def model_config(
    model: LSTMPredictor | ConstantVelocityPredictor, audit: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The architecture, interface and served choice of a predictor as plain JSON-able values.

    Args:
        model: The served trajectory model.
        audit: The study's selection figures behind the choice (None: not audited).
    """
    audit = audit if audit is not None else model.audit
    audit = json.loads(json.dumps(audit)) if audit is not None else None
    if isinstance(model, ConstantVelocityPredictor):
        return {
            "format": CV_FORMAT,
            "served": "cv",
            "audit": audit,
            "t_pred": model.t_pred,
            "input_columns": list(model.input_columns),
            "fps": model.fps,
        }
    lstm = model.nets_[0].lstm
    return {
        "format": FORMAT,
        "served": "lstm",
        "audit": audit,
        "t_pred": model.t_pred,
        "input_columns": list(model.input_columns),
        "fps": model.fps,
        "max_obs": model.max_obs,
        "target": model.target,
        "absolute_position": model.absolute_position,
        "frame": model.frame,
        "n_inputs": lstm.input_size,
        "hidden_size": lstm.hidden_size,
        "num_layers": lstm.num_layers,
        "ensemble": len(model.nets_),
        "params": json.loads(json.dumps(model.config)),
    }


def save_model(
    model: LSTMPredictor | ConstantVelocityPredictor,
    path: str | Path,
    audit: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` to ``path`` (torch file) and ``path.json`` (config), atomically.

    Args:
        model: The served trajectory model (LSTM or constant velocity).
        path: Model file.
        audit: The study's selection figures behind serving this model (None: not audited).

    Returns:
        The model path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    config = model_config(model, audit)
    nets = [] if isinstance(model, ConstantVelocityPredictor) else model.nets_
    payload = {"config": config, "state_dicts": [net.state_dict() for net in nets]}
    buffer = io.BytesIO()  # saving to a file would embed its (random, temporary) name
    torch.save(payload, buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    write_json(config, path.with_name(path.name + ".json"))
    return path


def load_model(path: str | Path) -> LSTMPredictor | ConstantVelocityPredictor:
    """Load a predictor written by :func:`save_model` (``weights_only=True``, no pickle code).

    Returns:
        An :class:`LSTMPredictor`, or a :class:`ConstantVelocityPredictor` when the file says
        the served model is constant velocity.

    Raises:
        InputError: The file is missing, unreadable or not a PRLP trajectory model.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(located(path, "no such model file"))
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu")
        config = payload["config"]
        if config.get("format") == CV_FORMAT:
            baseline = ConstantVelocityPredictor(
                t_pred=int(config["t_pred"]),
                fps=float(config["fps"]),
                input_columns=tuple(config["input_columns"]),
            )
            baseline.audit = config.get("audit")
            return baseline
        if config.get("format") != FORMAT:
            raise KeyError("format")
        nets = []
        for state in payload["state_dicts"]:
            net = TrajectoryNet(
                config["n_inputs"], config["hidden_size"], config["num_layers"], config["t_pred"]
            )
            net.load_state_dict(state)
            nets.append(net)
    except Exception as exc:  # torch raises many types for a bad file
        raise InputError(located(path, f"not a PRLP trajectory model ({exc})")) from exc
    return LSTMPredictor(
        nets,
        t_pred=config["t_pred"],
        input_columns=tuple(config["input_columns"]),
        fps=config["fps"],
        max_obs=config["max_obs"],
        target=config["target"],
        absolute_position=config.get("absolute_position", False),
        config=config.get("params", {}),
        audit=config.get("audit"),
        frame=config.get("frame", "vehicle"),
    )
