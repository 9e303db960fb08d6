"""Kernel-SVM risk-level classifiers (paper section 3.3.4, Tables II/III).

* :func:`make_svm`: standardisation + ``SVC`` with the paper's four kernels (polynomial kernels
  ``(γ x·s + 1)^d`` with ``γ = 1 / n_features``, as MATLAB's).
* :func:`fit_platt`: libsvm's Platt sigmoids of the one-vs-one pairs.
* :class:`LevelClassifier`: a fitted pipeline plus its numpy evaluator
  (:mod:`prlp.risk.fast_svm`: closed-form polynomial expansion, or the Gaussian kernel matrix;
  the same decision values as ``SVC`` up to float rounding), predicting level names and
  per-level probabilities in :data:`prlp.LEVELS` order from one decision pass
  (:meth:`LevelClassifier.predict_with_proba`). Saved with skops and loaded with an explicit
  allow-list of trusted types (never pickle); the evaluators are rebuilt on load, never saved. It
  reads *raw* states and embeds them itself (:func:`prlp.risk.symmetry.embed_states`,
  mirror-canonical when fitted so), so training, evaluation and serving cannot embed a state
  differently; the flag is saved with the model.

The speed measurement of the kernel study is :func:`prlp.risk.kernel_study.prediction_speed`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from prlp import LEVELS
from prlp.errors import InputError, located
from prlp.io import atomic_path, read_json, write_json
from prlp.risk.fast_svm import RBFSVM, PolynomialSVM, closed_form, ovo, pairwise_coupling, vote
from prlp.risk.operating_point import OperatingPoint, pair_offsets
from prlp.risk.symmetry import embed_states

KERNELS: dict[str, dict[str, object]] = {
    "linear": {"kernel": "linear"},
    "quadratic": {"kernel": "poly", "degree": 2, "coef0": 1.0},
    "cubic": {"kernel": "poly", "degree": 3, "coef0": 1.0},
    "gaussian": {"kernel": "rbf"},
}
"""SVC settings of the paper's kernel names."""

TRUSTED_TYPES: tuple[str, ...] = (
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.svm._classes.SVC",
    "numpy.ndarray",
    "numpy.dtype",
    "numpy.float64",
    "numpy.int32",
    "numpy.int64",
    "builtins.str",
    "builtins.float",
    "builtins.int",
    "builtins.list",
    "builtins.dict",
    "builtins.tuple",
    "builtins.slice",
)
"""The only types a saved classifier may contain: every type named in the file is checked against
this list before loading (skops itself trusts any scikit-learn type by default)."""


def make_svm(kernel: str, c: float, n_features: int, seed: int) -> Pipeline:
    """A standardise + SVC pipeline with one of the paper's kernels.

    Args:
        kernel: ``linear``, ``quadratic``, ``cubic`` or ``gaussian``.
        c: Box constraint C.
        n_features: Input width (sets ``γ = 1 / n_features`` on standardised inputs).
        seed: Seed of libsvm's shuffling.

    Returns:
        The unfitted pipeline (probabilities are calibrated separately, see :func:`fit_platt`).
    """
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {sorted(KERNELS)}")
    svc = SVC(
        C=c,
        gamma=1.0 / n_features,
        random_state=seed,
        cache_size=500,
        decision_function_shape="ovo",
        **KERNELS[kernel],  # type: ignore[arg-type]
    )
    return Pipeline([("scale", StandardScaler()), ("svc", svc)])


def fit_platt(decision: np.ndarray, y: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Platt sigmoids ``P(i | f) = 1 / (1 + exp(A f + B))`` of every one-vs-one pair.

    Fitted, as libsvm does, on out-of-fold decision values with Platt's smoothed targets, on the
    samples of the pair's two classes.

    Args:
        decision: Out-of-fold one-vs-one decision values (n, n_pairs).
        y: Class indices (n,).
        n_classes: Number of classes.

    Returns:
        Arrays ``A`` and ``B`` (n_pairs,).
    """
    from scipy.optimize import minimize

    a_out, b_out = [], []
    p = 0
    for i in range(n_classes):
        for j in range(i + 1, n_classes):
            mask = (y == i) | (y == j)
            f, pos = decision[mask, p], y[mask] == i
            n_pos, n_neg = int(pos.sum()), int((~pos).sum())
            target = np.where(pos, (n_pos + 1) / (n_pos + 2), 1 / (n_neg + 2))

            def loss(ab: np.ndarray, f: np.ndarray = f, target: np.ndarray = target) -> float:
                z = ab[0] * f + ab[1]
                # -[t log p + (1-t) log(1-p)] with p = 1/(1+e^z), computed stably
                return float(np.sum(np.logaddexp(0, z) - (1 - target) * z))

            start = np.array([0.0, np.log((n_neg + 1) / (n_pos + 1))])
            res = minimize(loss, start, method="L-BFGS-B")
            a_out.append(res.x[0])
            b_out.append(res.x[1])
            p += 1
    return np.asarray(a_out), np.asarray(b_out)


class LevelClassifier:
    """A fitted SVM pipeline that predicts level names and per-level probabilities.

    Args:
        pipeline: A fitted :func:`make_svm` pipeline whose classes are level names.
        kernel: Its kernel name.
        features: Input feature columns, in order.
        prob_a: Platt slopes per one-vs-one pair (:func:`fit_platt`); None = no probabilities.
        prob_b: Platt offsets per pair.
        mirror: The pipeline was fitted on mirror-canonical states (:mod:`prlp.risk.symmetry`);
            inputs are raw states either way and embedded here.
        operating_point: Offsets of the one-vs-one decision values towards the risky levels
            (:mod:`prlp.risk.operating_point`); None = the plain vote (the paper's).

    Attributes:
        evaluator_: The numpy evaluator of every prediction (:func:`prlp.risk.fast_svm.closed_form`;
            None for a kernel without one, which falls back to sklearn).
        fast_: The closed-form polynomial expansion (linear / poly kernels only, else None), whose
            weight count :func:`prlp.risk.training.prediction_cost` reads.
    """

    def __init__(
        self,
        pipeline: Pipeline,
        kernel: str,
        features: Sequence[str],
        prob_a: Sequence[float] | np.ndarray | None = None,
        prob_b: Sequence[float] | np.ndarray | None = None,
        mirror: bool = False,
        operating_point: OperatingPoint | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.kernel = kernel
        self.features = tuple(features)
        self.mirror = bool(mirror)
        self.svc_: SVC = pipeline.named_steps["svc"]
        self.classes_ = np.asarray(self.svc_.classes_).astype(str)
        self.prob_a = None if prob_a is None else np.asarray(prob_a, dtype=float)
        self.prob_b = None if prob_b is None else np.asarray(prob_b, dtype=float)
        evaluator = closed_form(pipeline)
        self.evaluator_: PolynomialSVM | RBFSVM | None = evaluator
        self.fast_: PolynomialSVM | None = (
            evaluator if isinstance(evaluator, PolynomialSVM) else None
        )
        self._column = np.array([LEVELS.index(c) for c in self.classes_], dtype=np.int64)
        self.operating_point: OperatingPoint | None = None
        self._offsets: np.ndarray | None = None
        self.set_operating_point(operating_point)

    def set_operating_point(self, operating_point: OperatingPoint | None) -> LevelClassifier:
        """Use ``operating_point``'s offsets in every later decision (None = the plain vote)."""
        self.operating_point = operating_point
        self._offsets = None
        if operating_point is not None and len(self.classes_) > 1:
            offsets = pair_offsets(
                self.classes_, operating_point.dangerous_bias, operating_point.risky_bias
            )
            self._offsets = offsets if offsets.any() else None
        return self

    def embed(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """The model's input embedding of raw states (columns :attr:`features`)."""
        return embed_states(X, self.features, self.mirror)

    def decision_function(self, X: np.ndarray, biased: bool = True) -> np.ndarray:  # noqa: N803
        """One-vs-one decision values of raw states (numpy evaluator where the kernel has one).

        Args:
            X: Raw states (columns :attr:`features`).
            biased: Add the operating point's offsets (what every prediction uses); False gives
                the SVM's own values (what the operating point is chosen on).
        """
        x = self.embed(X)
        if self.evaluator_ is not None:
            dec = self.evaluator_.decision_function(x)
        else:
            dec = ovo(self.pipeline.decision_function(x), len(self.classes_))
        if biased and self._offsets is not None:
            dec = dec + self._offsets
        return dec

    def predict(self, X: np.ndarray, biased: bool = True) -> np.ndarray:  # noqa: N803
        """Level name of every row (raw states); ``biased=False``: the plain vote."""
        x = np.asarray(X, dtype=float)
        if len(self.classes_) == 1:
            return np.full(len(x), self.classes_[0], dtype=object)
        return self.classes_[vote(self.decision_function(x, biased), len(self.classes_))]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Probabilities (n, 4) in :data:`prlp.LEVELS` order (absent levels 0).

        Platt-coupled when fitted with probabilities, from the SVM's own decision values (the
        Platt sigmoids were fitted on them; the operating point shifts the decision, not the
        probabilities); otherwise the predicted level gets 1.
        """
        return self.predict_with_proba(X)[1]

    def predict_with_proba(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: N803
        """:meth:`predict` and :meth:`predict_proba` from one decision pass.

        Returns:
            Level names (n,) and probabilities (n, 4), equal to the two methods' outputs.
        """
        x = np.asarray(X, dtype=float)
        n, n_classes = len(x), len(self.classes_)
        out = np.zeros((n, len(LEVELS)))
        if n_classes == 1:
            out[:, self._column[0]] = 1.0
            return np.full(n, self.classes_[0], dtype=object), out
        raw = self.decision_function(x, biased=False)
        winner = vote(raw if self._offsets is None else raw + self._offsets, n_classes)
        if self.prob_a is not None and self.prob_b is not None:
            out[:, self._column] = pairwise_coupling(raw, self.prob_a, self.prob_b, n_classes)
        else:
            out[np.arange(n), self._column[winner]] = 1.0
        return self.classes_[winner], out

    def save(self, directory: str | Path, name: str) -> Path:
        """Write ``<name>.skops`` (the pipeline) and ``<name>.json`` (kernel, features, Platt)."""
        import skops.io as sio

        directory = Path(directory)
        with atomic_path(directory / f"{name}.skops") as tmp:
            _write_deterministic_zip(sio.dumps(self.pipeline), tmp)
        meta = {
            "kernel": self.kernel,
            "features": list(self.features),
            "classes": self.classes_.tolist(),
            "prob_a": None if self.prob_a is None else self.prob_a.tolist(),
            "prob_b": None if self.prob_b is None else self.prob_b.tolist(),
            "mirror_symmetric": self.mirror,
            "operating_point": (
                None if self.operating_point is None else self.operating_point.to_dict()
            ),
        }
        write_json(meta, directory / f"{name}.json")
        return directory / f"{name}.skops"

    @classmethod
    def load(cls, directory: str | Path, name: str) -> LevelClassifier:
        """Load a classifier saved by :meth:`save`, refusing any type outside the allow-list.

        Raises:
            InputError: The files are missing or hold an untrusted type.
        """
        import skops.io as sio

        path = Path(directory) / f"{name}.skops"
        if not path.exists():
            raise InputError(located(path, "no such classifier file"))
        found = sorted(stored_types(path) | set(sio.get_untrusted_types(file=path)))
        untrusted = [t for t in found if t not in TRUSTED_TYPES]
        if untrusted:
            raise InputError(located(path, f"refusing untrusted type(s) {', '.join(untrusted)}"))
        pipeline = sio.load(path, trusted=found)
        meta = _checked_meta(read_json(Path(directory) / f"{name}.json"), pipeline, path)
        return cls(
            pipeline,
            meta["kernel"],
            meta["features"],
            meta["prob_a"],
            meta["prob_b"],
            bool(meta.get("mirror_symmetric", False)),  # classifiers saved before the flag: raw
            # older files: the plain vote; a malformed entry is refused, naming the file
            OperatingPoint.from_dict(meta.get("operating_point"), Path(directory) / f"{name}.json"),
        )


def _checked_meta(meta: Any, pipeline: Any, model: Path) -> dict[str, Any]:
    """The sidecar ``<name>.json`` of a saved classifier, every key :meth:`load` reads checked.

    Raises:
        InputError: Names the file and the key: not a mapping, no kernel, features that are not
            a list of names, or Platt parameters that are not one number per one-vs-one pair
            of the SVM's classes.
    """
    where = model.with_suffix(".json")
    if not isinstance(meta, dict):
        raise InputError(located(where, "not a classifier description (expected an object)"))
    if not isinstance(meta.get("kernel"), str):
        raise InputError(located(where, "'kernel' must be the kernel's name"))
    features = meta.get("features")
    if (
        not isinstance(features, list)
        or not features
        or not all(isinstance(f, str) for f in features)
    ):
        raise InputError(located(where, "'features' must be a list of column names"))
    steps = getattr(pipeline, "named_steps", {})
    if "svc" not in steps:
        raise InputError(located(model, "not a PRLP classifier pipeline (no 'svc' step)"))
    n = len(steps["svc"].classes_)
    pairs = n * (n - 1) // 2
    for key in ("prob_a", "prob_b"):
        value = meta.get(key)
        if value is None:
            continue
        numbers = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
        if not numbers or len(value) != pairs:
            raise InputError(
                located(where, f"{key!r} must hold {pairs} numbers (one per pair of {n} classes)")
            )
    if (meta.get("prob_a") is None) != (meta.get("prob_b") is None):
        raise InputError(located(where, "'prob_a' and 'prob_b' come together or not at all"))
    return meta


_ID = re.compile(r'(?<="__id__": )\d+|(?<=")\d+(?=\.npy")')


def _write_deterministic_zip(data: bytes, path: Path) -> None:
    """Rewrite a skops zip so that the same model always gives the same bytes (for DVC).

    skops names objects and array files by ``id()`` (memory addresses) and stamps entries with
    the current time; both are renumbered/fixed here (ids in order of first appearance).
    """
    import io
    import zipfile

    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(path, "w") as dst:
        schema = src.read("schema.json").decode()
        ids: dict[str, str] = {}
        for found in _ID.findall(schema):
            ids.setdefault(found, str(len(ids) + 1))
        renamed = _ID.sub(lambda m: ids[m.group(0)], schema)
        entries = []
        for info in src.infolist():
            name = info.filename
            if name == "schema.json":
                payload = renamed.encode()
            else:
                payload = src.read(info)
                stem = name.removesuffix(".npy")
                name = f"{ids.get(stem, stem)}.npy" if name.endswith(".npy") else name
            entries.append((name, info, payload))
        for name, info, payload in sorted(entries, key=lambda e: e[0]):
            entry = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            entry.compress_type = info.compress_type
            entry.external_attr = info.external_attr
            dst.writestr(entry, payload)


def stored_types(path: Path) -> set[str]:
    """Every ``module.Class`` named in a skops file's schema (the allow-list is checked on all)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            schema = json.loads(zf.read("schema.json"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(located(path, f"not a skops file ({exc})")) from exc
    found: set[str] = set()
    stack: list[object] = [schema]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if "__class__" in node:
                found.add(f"{node.get('__module__', '')}.{node['__class__']}")
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found
