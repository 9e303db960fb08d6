"""MLflow pyfunc wrappers: the served risk model and the trajectory model.

Both are logged as *models from code* (:mod:`prlp.registry.risk_model_code`,
:mod:`prlp.registry.trajectory_model_code`): MLflow stores the code file, not a pickled object,
and the prlp package itself is bundled with the model (``code_paths``), so
``models:/prlp-risk@champion`` loads with the code it was trained with.

* ``prlp-risk``: input = observed tracks as a features-like DataFrame (the ``features`` schema);
  output = the future risk-level sequence of every observed state, one row per horizon ``k``, in
  the ``risk`` schema (predicted ``x, y, vx, vy, ttc``, ``level`` and per-level probabilities).
  Its only artifact is the directory written by ``RiskPredictor.save``.
* ``prlp-trajectory``: input = the same DataFrame; output = predicted positions ``(x, y)`` per
  observed state and horizon ``k`` (columns ``track_id, frame, k, x, y``).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import mlflow.pyfunc
import pandas as pd

DEFAULT_PREDICTOR_CLASS = "prlp.predictor:RiskPredictor"


def load_class(spec: str) -> Any:
    """Import ``"package.module:Name"``."""
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


class RiskModel(mlflow.pyfunc.PythonModel):
    """pyfunc around ``prlp.predictor.RiskPredictor`` (artifact ``predictor`` = its directory).

    The model config key ``predictor_class`` (``"module:Class"``) names the predictor class; it
    must offer ``load(directory)`` and ``predict(features) -> DataFrame``.
    """

    def load_context(self, context: mlflow.pyfunc.PythonModelContext) -> None:
        """Load the saved predictor from the model's artifacts."""
        config = context.model_config or {}
        cls = load_class(config.get("predictor_class", DEFAULT_PREDICTOR_CLASS))
        self.predictor = cls.load(Path(context.artifacts["predictor"]))

    def predict(
        self,
        context: mlflow.pyfunc.PythonModelContext,
        model_input: pd.DataFrame,
        params: dict[str, Any] | None = None,
    ) -> pd.DataFrame:
        """Future risk-level sequences of every observed state in ``model_input``."""
        out = self.predictor.predict(pd.DataFrame(model_input))
        return out.reset_index(drop=True)


class TrajectoryModel(mlflow.pyfunc.PythonModel):
    """pyfunc around a saved trajectory predictor (artifact ``model``).

    The predictor follows the :mod:`prlp.trajectory` interface: ``t_pred``, ``input_columns``,
    ``predict(histories) -> (n, t_pred, 2)``; histories are the most recent ``max_obs`` rows.
    """

    def load_context(self, context: mlflow.pyfunc.PythonModelContext) -> None:
        """Load the trajectory model file."""
        config = context.model_config or {}
        loader = load_class(config.get("loader", "prlp.trajectory.persistence:load_model"))
        self.model = loader(Path(context.artifacts["model"]))
        self.max_obs = int(config.get("max_obs") or getattr(self.model, "max_obs", 12) or 12)

    def predict(
        self,
        context: mlflow.pyfunc.PythonModelContext,
        model_input: pd.DataFrame,
        params: dict[str, Any] | None = None,
    ) -> pd.DataFrame:
        """Predicted positions after every observed state (from its second frame on)."""
        return predict_positions(self.model, pd.DataFrame(model_input), self.max_obs)


def predict_positions(model: Any, features: pd.DataFrame, max_obs: int) -> pd.DataFrame:
    """Run a trajectory predictor after every observed state of every track.

    Args:
        model: A :mod:`prlp.trajectory` predictor.
        features: Features-like table (``track_id, frame`` and the model's input columns).
        max_obs: Longest history given to the model.

    Returns:
        Columns ``track_id, frame, k, x, y`` (frame = last observed frame, k = 1..t_pred).
    """
    import numpy as np

    cols = list(model.input_columns)
    table = features.sort_values(["track_id", "frame"], kind="stable")
    histories, keys = [], []
    for track_id, group in table.groupby("track_id", sort=True):
        values = group[cols].to_numpy(dtype=float)
        frames = group["frame"].to_numpy()
        for end in range(2, len(group) + 1):
            histories.append(values[max(0, end - max_obs) : end])
            keys.append((str(track_id), int(frames[end - 1])))
    if not histories:
        return pd.DataFrame({"track_id": [], "frame": [], "k": [], "x": [], "y": []})
    pred = np.asarray(model.predict(histories), dtype=float)
    n, t_pred = pred.shape[0], pred.shape[1]
    return pd.DataFrame(
        {
            "track_id": np.repeat([k[0] for k in keys], t_pred),
            "frame": np.repeat([k[1] for k in keys], t_pred).astype("int64"),
            "k": np.tile(np.arange(1, t_pred + 1), n).astype("int64"),
            "x": pred[:, :, 0].ravel(),
            "y": pred[:, :, 1].ravel(),
        }
    )
