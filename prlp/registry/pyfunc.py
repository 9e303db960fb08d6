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
* ``prlp-risk-classifier``: input = states (columns ``x, y, vx, vy, ttc``); output = ``level``
  and per-level probabilities, from the same :class:`prlp.risk.classifier.LevelClassifier` the
  served predictor uses (its state embedding and warning operating point included). Its only
  artifact is the folder of ``phi_all.skops`` and ``phi_all.json`` (skops, loaded with the
  type allow-list; never pickle).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import mlflow.pyfunc
import pandas as pd

DEFAULT_PREDICTOR_CLASS = "prlp.predictor:RiskPredictor"


ALLOWED_CLASSES = frozenset({DEFAULT_PREDICTOR_CLASS, "prlp.trajectory.persistence:load_model"})
"""What a model config may name (``predictor_class``, ``loader``): nothing else is imported."""


def load_class(spec: str) -> Any:
    """Import ``"package.module:Name"`` if it is in :data:`ALLOWED_CLASSES`.

    Raises:
        UnsafeModelError: Any other name (a model config must not pick the code that runs).
    """
    if spec not in ALLOWED_CLASSES:
        from prlp.errors import UnsafeModelError

        raise UnsafeModelError(f"model config names {spec!r}: not an allowed prlp class")
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


class RiskModel(mlflow.pyfunc.PythonModel):
    """pyfunc around ``prlp.predictor.RiskPredictor`` (artifact ``predictor`` = its directory).

    The model config key ``predictor_class`` may only name ``prlp.predictor:RiskPredictor``; the
    predictor is read by :func:`prlp.registry.serving.load_predictor`, the loader
    ``prlp predict`` uses (safe formats only).
    """

    def load_context(self, context: mlflow.pyfunc.PythonModelContext) -> None:
        """Load the saved predictor from the model's artifacts (the CLI's safe loader)."""
        from prlp.registry.serving import load_predictor

        config = context.model_config or {}
        self.predictor = load_predictor(Path(context.artifacts["predictor"]), config)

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
    ``predict(histories) -> (n, t_pred, 2)``. Histories are built by the one history builder
    (:func:`prlp.predictor.predict_positions` → :func:`prlp.history.build_histories`): cut at
    gaps, one prediction per observed state with at least ``min_obs`` frames, the most recent
    ``max_obs`` rows, inputs from ``view`` (``runtime`` = causal columns, the default). The
    model config keys ``min_obs``/``max_obs``/``view`` override the values the model records.
    """

    def load_context(self, context: mlflow.pyfunc.PythonModelContext) -> None:
        """Load the trajectory model file."""
        config = context.model_config or {}
        loader = load_class(config.get("loader", "prlp.trajectory.persistence:load_model"))
        self.model = loader(Path(context.artifacts["model"]))
        recorded = getattr(self.model, "config", None) or {}
        self.max_obs = int(config.get("max_obs") or getattr(self.model, "max_obs", 12) or 12)
        self.min_obs = int(config.get("min_obs") or recorded.get("min_obs") or 4)
        self.view = str(config.get("view") or "runtime")

    def predict(
        self,
        context: mlflow.pyfunc.PythonModelContext,
        model_input: pd.DataFrame,
        params: dict[str, Any] | None = None,
    ) -> pd.DataFrame:
        """Predicted positions after every observed state with ``min_obs`` frames of history."""
        from prlp.predictor import predict_positions

        return predict_positions(
            self.model,
            pd.DataFrame(model_input),
            min_obs=self.min_obs,
            max_obs=self.max_obs,
            view=self.view,
        )


class ClassifierModel(mlflow.pyfunc.PythonModel):
    """pyfunc around Φ_all (artifact ``classifier`` = folder of ``phi_all.skops``/``.json``).

    Predicts exactly as the served predictor classifies a state: the mirror embedding and the
    warning operating point saved with the classifier are applied (a bare scikit-learn pipeline
    would skip both).
    """

    def load_context(self, context: mlflow.pyfunc.PythonModelContext) -> None:
        """Load Φ_all with the skops type allow-list."""
        from prlp.risk.classifier import LevelClassifier

        self.classifier = LevelClassifier.load(Path(context.artifacts["classifier"]), "phi_all")

    def predict(
        self,
        context: mlflow.pyfunc.PythonModelContext,
        model_input: pd.DataFrame,
        params: dict[str, Any] | None = None,
    ) -> pd.DataFrame:
        """``level`` and ``p_<level>`` of every row of ``model_input`` (raw states)."""
        from prlp.schema import probability_columns

        frame = pd.DataFrame(model_input)
        levels, proba = self.classifier.predict_with_proba(
            frame[list(self.classifier.features)].to_numpy(dtype=float)
        )
        return pd.DataFrame({"level": levels.astype(str), **probability_columns(proba)})
