"""The pedestrian-vs-other decision on LiDAR clusters: a logistic model stored as plain JSON.

The model is a standardised logistic regression over the shape features of
:func:`prlp.perception.features.cluster_features` (quadratic terms included, so a band such as
"top 1.2–2.0 m" is expressible). It is trained by :mod:`prlp.perception.train_classifier` on
real labelled KITTI frames plus simulated scans of several sensors, and shipped as
``prlp/perception/models/pedestrian_classifier.json``: feature names, means, scales,
coefficients, intercept, decision threshold and how it was trained. No pickle is ever read.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from prlp.errors import InputError, located

SHIPPED = Path(__file__).with_name("models") / "pedestrian_classifier.json"


@dataclass(frozen=True)
class PedestrianModel:
    """Standardised logistic regression over named cluster features.

    Attributes:
        features: Feature names (columns of :func:`feature_matrix`).
        mean: Per-feature mean used for standardisation.
        scale: Per-feature scale used for standardisation.
        coef: Logistic coefficients (standardised features).
        intercept: Logistic intercept.
        threshold: Probability at or above which a cluster is a pedestrian.
        info: Free-form training record (data, counts, held-out figures).
    """

    features: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: float
    threshold: float = 0.5
    info: dict[str, Any] = field(default_factory=dict)

    def probability(self, columns: dict[str, np.ndarray]) -> np.ndarray:
        """Pedestrian probability of each cluster from its base feature columns."""
        x = feature_matrix(columns, self.features)
        z = (x - self.mean) / self.scale
        logit = z @ self.coef + self.intercept
        return 1.0 / (1.0 + np.exp(-np.clip(logit, -40, 40)))

    def to_json(self) -> dict[str, Any]:
        """The JSON document of the model."""
        return {
            "kind": "logistic",
            "features": list(self.features),
            "mean": [float(v) for v in self.mean],
            "scale": [float(v) for v in self.scale],
            "coef": [float(v) for v in self.coef],
            "intercept": float(self.intercept),
            "threshold": float(self.threshold),
            "info": self.info,
        }

    def save(self, path: Path) -> Path:
        """Write the model as JSON, atomically (a failed write leaves the old model whole)."""
        from prlp.io import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def feature_matrix(columns: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray:
    """Stack feature columns; ``a*b`` names are products, ``a^2`` squares of base columns."""
    out = []
    for name in names:
        if name.endswith("^2"):
            v = columns[name[:-2]] ** 2
        elif "*" in name:
            a, b = name.split("*", 1)
            v = columns[a] * columns[b]
        else:
            v = columns[name]
        out.append(np.asarray(v, dtype=np.float64))
    return np.column_stack(out) if out else np.zeros((0, 0))


def from_json(doc: dict[str, Any], source: Path | None = None) -> PedestrianModel:
    """Build a model from its JSON document.

    Raises:
        InputError: A key is missing or the arrays disagree in length.
    """
    try:
        if doc.get("kind") != "logistic":
            raise KeyError("kind")
        features = tuple(str(f) for f in doc["features"])
        arrays = [np.asarray(doc[k], dtype=np.float64) for k in ("mean", "scale", "coef")]
        model = PedestrianModel(
            features,
            mean=arrays[0],
            scale=arrays[1],
            coef=arrays[2],
            intercept=float(doc["intercept"]),
            threshold=float(doc.get("threshold", 0.5)),
            info=dict(doc.get("info", {})),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(located(source, f"not a pedestrian classifier ({exc})")) from exc
    if not all(len(a) == len(features) for a in arrays) or (model.scale <= 0).any():
        raise InputError(located(source, "pedestrian classifier arrays disagree in length"))
    return model


@lru_cache(maxsize=8)
def _load_cached(path: str, mtime: float) -> PedestrianModel:
    del mtime  # part of the cache key only
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(located(p, f"unreadable pedestrian classifier ({exc})")) from exc
    return from_json(doc, p)


def load(path: str | Path | None = None) -> PedestrianModel:
    """Load a classifier JSON file (``None`` = the shipped one); cached per file version.

    Raises:
        InputError: The file is missing or not a classifier.
    """
    p = Path(path) if path else SHIPPED
    if not p.is_file():
        raise InputError(located(p, "pedestrian classifier file not found"))
    return _load_cached(str(p.resolve()), p.stat().st_mtime)
