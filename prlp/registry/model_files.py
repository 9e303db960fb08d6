"""The three models of a retrain as MLflow pyfunc folders, ready to log.

Formats: the trajectory model is a pyfunc around the torch ``state_dict`` file (loaded with
``weights_only=True``); the classifier is a pyfunc around Φ_all's ``skops`` files, predicting as
the served predictor classifies (state embedding and warning operating point included); the
risk model is a pyfunc (models from code) around the ``RiskPredictor`` directory, with an explicit
signature built from the ``features``/``risk`` Arrow schemas and an input example. Requirements
are passed explicitly (inference would cost ~15 s a model) and the prlp package is bundled with
each pyfunc (``code_paths``), so serving needs no prlp install.
"""

from __future__ import annotations

import importlib.metadata
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from prlp.errors import InputError, PRLPError, located

if TYPE_CHECKING:
    from mlflow.models import ModelSignature

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The prlp package directory, bundled (in part) with the pyfunc models."""

BUNDLED_MODULES = (
    "__init__.py",
    "config.py",
    "errors.py",
    "history.py",
    "io.py",
    "paths.py",
    "predictor.py",
    "predictor_config.py",
    "protocol.py",
    "schema.py",
    "timeseries.py",
)
"""Top-level modules of prlp that inference imports (the explicit list; nothing else)."""
BUNDLED_SUBPACKAGES = ("features", "risk", "trajectory")
"""Core subpackages that inference imports, copied whole."""
BUNDLED_REGISTRY = (
    "__init__.py",
    "pyfunc.py",
    "serving.py",
    "risk_model_code.py",
    "trajectory_model_code.py",
    "classifier_model_code.py",
)
"""The serving part of :mod:`prlp.registry` (not the gate, tracking or MLflow client code).

The demo, the CLI, the flows, bags, perception, sim, datasets, report and the DVC helpers are
never bundled: ``tests/test_registry_bundle.py`` loads and runs a model with only this bundle on
the path."""

_REQUIREMENTS = ("mlflow", "pandas", "numpy", "pyarrow", "scikit-learn", "skops", "scipy", "torch")


@dataclass(frozen=True)
class ModelParts:
    """What a retrain produced, on disk.

    Attributes:
        predictor: Directory written by ``RiskPredictor.save`` (the served model).
        classifier: A fitted scikit-learn estimator or a ``LevelClassifier`` (None = skip).
        trajectory: The trajectory model file (torch ``state_dict`` format; None = skip, e.g.
            the constant-velocity baseline has no weights).
        predictor_class: ``"module:Class"`` of the predictor (default: ``prlp.predictor``).
    """

    predictor: Path
    classifier: Any = None
    trajectory: Path | None = None
    predictor_class: str = "prlp.predictor:RiskPredictor"

    @classmethod
    def from_predictor_dir(cls, directory: str | Path) -> ModelParts:
        """The parts of a directory written by ``RiskPredictor.save``.

        The classifier is Φ_all (``phi_all.skops``, loaded through ``LevelClassifier.load`` and
        its type allow-list); the trajectory model is ``trajectory.pt`` when the predictor uses
        the LSTM (the constant-velocity baseline has no weights to register).

        Raises:
            InputError: ``predictor.json`` is missing, or names an LSTM without its weights.
        """
        directory = Path(directory)
        if not (directory / "predictor.json").exists():
            raise InputError(located(directory, "no predictor.json: not a saved RiskPredictor"))
        from prlp.io import read_json_object
        from prlp.risk.classifier import LevelClassifier

        # what predictor.json says it serves, not whichever trajectory.pt lies in the folder
        serves_lstm = read_json_object(directory / "predictor.json").get("trajectory") == "lstm"
        trajectory = directory / "trajectory.pt"
        if serves_lstm and not trajectory.is_file():
            raise InputError(located(trajectory, "missing: predictor.json serves an LSTM"))
        return cls(
            predictor=directory,
            classifier=LevelClassifier.load(directory, "phi_all"),
            trajectory=trajectory if serves_lstm else None,
        )


def pip_requirements() -> list[str]:
    """Pinned requirements of the pyfunc models (the versions installed here)."""
    out = []
    for dist in _REQUIREMENTS:
        try:
            version = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
        out.append(f"{dist}=={version.split('+')[0]}")
    return out


def features_signature() -> ModelSignature:
    """Signature of ``prlp-risk``: ``features`` columns in, ``risk`` columns out.

    Built from the Arrow schemas (nullable columns are optional inputs), not inferred from an
    example, so it does not depend on which values the example happens to hold.
    """
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    from prlp.schema import FEATURES, RISK

    def spec(schema: Any) -> Any:
        return Schema(
            [ColSpec(_mlflow_type(f.type), f.name, required=not f.nullable) for f in schema]
        )

    return ModelSignature(inputs=spec(FEATURES), outputs=spec(RISK))


def example_features(rows: int = 6) -> pd.DataFrame:
    """A small features table (one pedestrian crossing ahead) used as the input example."""
    import numpy as np

    from prlp.schema import validate

    t = np.arange(rows) / 6.5
    x = 12.0 - 1.0 * t
    y = -3.0 + 1.3 * t
    vx = np.r_[0.0, np.diff(x) * 6.5]
    vy = np.r_[0.0, np.diff(y) * 6.5]
    dist = np.hypot(x, y)
    closing = -(vx * x + vy * y) / dist
    ttc = np.where(closing > 0, np.minimum(dist / np.where(closing > 0, closing, 1.0), 10.0), 10.0)
    df = pd.DataFrame(
        {
            "dataset": "example",
            "scene": "example",
            "track_id": "example-1",
            "frame": np.arange(rows),
            "t": t,
            "x": x,
            "y": y,
            "ego_speed": 5.0,
            "ego_yaw_rate": 0.0,
            "source": "example",
            "vx": vx,
            "vy": vy,
            "ttc": ttc,
        }
    )
    from prlp.features.causal import with_causal_columns

    # x, y here are exact (raw) positions, so the runtime view is their past-only filter.
    df = with_causal_columns(df, window_s=1.0, ttc_cap_s=10.0, fps=6.5)
    return validate(df, "features", "example features")


def code_bundle(root: Path) -> Path:
    """Copy the parts of prlp that inference needs to ``root/prlp`` and return that path.

    Exactly :data:`BUNDLED_MODULES`, :data:`BUNDLED_SUBPACKAGES` and :data:`BUNDLED_REGISTRY`.

    Raises:
        PRLPError: A listed file is missing (the list is out of date).
    """
    import shutil

    target = root / "prlp"
    (target / "registry").mkdir(parents=True, exist_ok=True)
    files = [*BUNDLED_MODULES, *(f"registry/{name}" for name in BUNDLED_REGISTRY)]
    for name in files:
        if not (PACKAGE_DIR / name).is_file():
            raise PRLPError(f"{PACKAGE_DIR / name}: listed in the model code bundle but missing")
        shutil.copy2(PACKAGE_DIR / name, target / name)
    for sub in BUNDLED_SUBPACKAGES:
        if not (PACKAGE_DIR / sub / "__init__.py").is_file():
            raise PRLPError(f"{PACKAGE_DIR / sub}: listed in the model code bundle but missing")
        shutil.copytree(
            PACKAGE_DIR / sub, target / sub, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    return target


def save_risk_model(parts: ModelParts, path: Path, example: pd.DataFrame | None = None) -> None:
    """Write the ``prlp-risk`` pyfunc model to ``path`` (a new directory)."""
    import mlflow.pyfunc

    example = example_features() if example is None else example
    with tempfile.TemporaryDirectory(prefix="prlp-code-") as code:
        mlflow.pyfunc.save_model(
            str(path),
            python_model=str(Path(__file__).with_name("risk_model_code.py")),
            artifacts={"predictor": str(parts.predictor)},
            model_config={"predictor_class": parts.predictor_class},
            signature=features_signature(),
            input_example=example.head(20),
            pip_requirements=pip_requirements(),
            code_paths=[str(code_bundle(Path(code)))],
        )


def save_trajectory_model(
    model_file: Path,
    path: Path,
    served: Mapping[str, Any] | None = None,
    example: pd.DataFrame | None = None,
) -> None:
    """Write the ``prlp-trajectory`` pyfunc model (around the state-dict file) to ``path``.

    Args:
        model_file: The trajectory model file.
        path: Model folder to write.
        served: ``min_obs``, ``max_obs`` and ``view`` of the served risk predictor, recorded
            as the pyfunc's model config so that both served models predict from the same
            states (None: the values the model file records).
        example: Input example (default: a small synthetic features table).
    """
    import mlflow.pyfunc

    files = {"model": str(model_file)}
    sidecar = model_file.with_name(model_file.name + ".json")
    if sidecar.exists():
        files["config"] = str(sidecar)
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    outputs = Schema(
        [
            ColSpec("string", "track_id"),
            ColSpec("long", "frame"),
            ColSpec("long", "k"),
            ColSpec("double", "x"),
            ColSpec("double", "y"),
        ]
    )
    with tempfile.TemporaryDirectory(prefix="prlp-code-") as code:
        mlflow.pyfunc.save_model(
            str(path),
            python_model=str(Path(__file__).with_name("trajectory_model_code.py")),
            artifacts=files,
            signature=ModelSignature(inputs=features_signature().inputs, outputs=outputs),
            input_example=(example_features() if example is None else example).head(20),
            model_config=dict(served) if served else None,
            pip_requirements=pip_requirements(),
            code_paths=[str(code_bundle(Path(code)))],
        )


def save_classifier_model(classifier: Any, path: Path) -> None:
    """Write the ``prlp-risk-classifier`` pyfunc (around Φ_all's skops files) to ``path``.

    Args:
        classifier: The served :class:`prlp.risk.classifier.LevelClassifier`; the pyfunc
            predicts with it as the served predictor does (embedding, operating point).
        path: Model folder to write.
    """
    import mlflow.pyfunc
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    from prlp import LEVELS
    from prlp.schema import probability_column

    inputs = Schema([ColSpec("double", name) for name in classifier.features])
    outputs = Schema(
        [ColSpec("string", "level")]
        + [ColSpec("double", probability_column(level)) for level in LEVELS]
    )
    example = pd.DataFrame(
        [[12.0, 1.5, -2.0, -0.5, 4.0], [6.0, -3.0, -0.5, 0.2, 10.0]],
        columns=["x", "y", "vx", "vy", "ttc"],
    )[list(classifier.features)]
    with (
        tempfile.TemporaryDirectory(prefix="prlp-code-") as code,
        tempfile.TemporaryDirectory(prefix="prlp-phi-") as folder,
    ):
        classifier.save(folder, "phi_all")
        mlflow.pyfunc.save_model(
            str(path),
            python_model=str(Path(__file__).with_name("classifier_model_code.py")),
            artifacts={"classifier": folder},
            signature=ModelSignature(inputs=inputs, outputs=outputs),
            input_example=example,
            pip_requirements=pip_requirements(),
            code_paths=[str(code_bundle(Path(code)))],
            metadata={
                "kernel": classifier.kernel,
                "features": list(classifier.features),
                "classes": [str(c) for c in classifier.classes_],
            },
        )


def _mlflow_type(arrow_type: Any) -> str:
    import pyarrow as pa

    if pa.types.is_string(arrow_type):
        return "string"
    if pa.types.is_integer(arrow_type):
        return "long"
    if pa.types.is_boolean(arrow_type):
        return "boolean"
    return "double"
