"""Saving and loading LSTM predictors without pickle: state dicts + config in one torch file.

The file loads with ``torch.load(path, weights_only=True)``: it holds only tensors and plain
containers. A JSON sidecar (``<path>.json``) repeats the config for humans and tools. Both are
byte-identical for the same model (DVC compares hashes).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from prlp.errors import InputError, located
from prlp.io import atomic_path, write_json
from prlp.trajectory.lstm import LSTMPredictor, TrajectoryNet

FORMAT = "prlp.trajectory.lstm/1"


def model_config(model: LSTMPredictor) -> dict[str, Any]:
    """The architecture and interface of a predictor as plain JSON-able values."""
    lstm = model.nets_[0].lstm
    return {
        "format": FORMAT,
        "t_pred": model.t_pred,
        "input_columns": list(model.input_columns),
        "fps": model.fps,
        "max_obs": model.max_obs,
        "target": model.target,
        "absolute_position": model.absolute_position,
        "n_inputs": lstm.input_size,
        "hidden_size": lstm.hidden_size,
        "num_layers": lstm.num_layers,
        "ensemble": len(model.nets_),
        "params": json.loads(json.dumps(model.config)),
    }


def save_model(model: LSTMPredictor, path: str | Path) -> Path:
    """Write ``model`` to ``path`` (torch file) and ``path.json`` (config), atomically.

    Returns:
        The model path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    config = model_config(model)
    payload = {"config": config, "state_dicts": [net.state_dict() for net in model.nets_]}
    buffer = io.BytesIO()  # saving to a file would embed its (random, temporary) name
    torch.save(payload, buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    write_json(config, path.with_name(path.name + ".json"))
    return path


def load_model(path: str | Path) -> LSTMPredictor:
    """Load a predictor written by :func:`save_model` (``weights_only=True``, no pickle code).

    Raises:
        InputError: The file is missing, unreadable or not a PRLP trajectory model.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(located(path, "no such model file"))
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu")
        config = payload["config"]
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
    )
