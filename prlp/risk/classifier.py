"""Kernel-SVM risk-level classifiers (paper section 3.3.4, Tables II/III).

* :func:`make_svm`: standardisation + ``SVC`` with the paper's four kernels (polynomial kernels
  ``(γ x·s + 1)^d`` with ``γ = 1 / n_features``, as MATLAB's).
* :class:`PolynomialSVM`: an exact closed-form evaluator of a fitted linear/polynomial ``SVC``.
  Expanding ``(γ x·s + c0)^d`` by the multinomial theorem turns ``Σ_i α_i K(x, s_i)`` into a
  weighted sum of the monomials of ``x`` up to degree d, so every pairwise decision function is one
  matrix product of the monomial features with a precomputed weight matrix, independent of the
  number of support vectors.
* :class:`LevelClassifier`: a fitted pipeline plus its fast evaluator, predicting level names and
  per-level probabilities in :data:`prlp.LEVELS` order. Saved with skops and loaded with an
  explicit allow-list of trusted types (never pickle). It reads *raw* states and embeds them
  itself (:func:`prlp.risk.symmetry.embed_states`, mirror-canonical when fitted so), so training,
  evaluation and serving cannot embed a state differently; the flag is saved with the model.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from itertools import combinations_with_replacement
from pathlib import Path

import numpy as np
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from prlp import LEVELS
from prlp.errors import InputError, located
from prlp.io import atomic_path, read_json, write_json
from prlp.risk.symmetry import embed_states

KERNELS: dict[str, dict[str, object]] = {
    "linear": {"kernel": "linear"},
    "quadratic": {"kernel": "poly", "degree": 2, "coef0": 1.0},
    "cubic": {"kernel": "poly", "degree": 3, "coef0": 1.0},
    "gaussian": {"kernel": "rbf"},
}
"""SVC settings of the paper's kernel names."""

CHUNK_ROWS = 16_384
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


def _monomials(n_features: int, degree: int) -> list[tuple[int, ...]]:
    return [
        combo
        for d in range(degree + 1)
        for combo in combinations_with_replacement(range(n_features), d)
    ]


def _monomial_rows(zt: np.ndarray, terms: list[tuple[int, ...]]) -> np.ndarray:
    """Monomials of the columns of ``zt`` (d, n) as rows (n_terms, n); each row is contiguous."""
    out = np.empty((len(terms), zt.shape[1]), dtype=float)
    index: dict[tuple[int, ...], int] = {(): 0}
    for j, term in enumerate(terms):
        if not term:
            out[j] = 1.0
        else:
            np.multiply(out[index[term[:-1]]], zt[term[-1]], out=out[j])
        index[term] = j
    return out


class PolynomialSVM:
    """Exact closed-form decision function of a fitted linear or polynomial ``SVC``.

    Args:
        pipeline: A fitted ``make_svm`` pipeline (or a bare SVC) with a linear or poly kernel.

    Attributes:
        classes_: The SVC's classes.
        terms_: Monomials (tuples of feature indices) of the expansion.
        weights_: (n_terms, n_pairs) weights; the decision is ``monomials(x) @ weights_ + b``.
    """

    def __init__(self, pipeline: Pipeline | SVC) -> None:
        if isinstance(pipeline, Pipeline):
            self.scaler_: StandardScaler | None = pipeline.named_steps["scale"]
            svc: SVC = pipeline.named_steps["svc"]
        else:
            self.scaler_, svc = None, pipeline
        if svc.kernel == "linear":
            degree, gamma, coef0 = 1, 1.0, 0.0
        elif svc.kernel == "poly":
            degree, gamma, coef0 = int(svc.degree), float(svc._gamma), float(svc.coef0)
        else:
            raise ValueError(f"no closed form for kernel {svc.kernel!r}")
        self.classes_ = svc.classes_
        sv = svc.support_vectors_
        n_classes = len(self.classes_)
        starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
        pairs = [(i, j) for i in range(n_classes) for j in range(i + 1, n_classes)]
        alpha = np.zeros((len(sv), len(pairs)))
        for p, (i, j) in enumerate(pairs):
            si, sj = slice(starts[i], starts[i + 1]), slice(starts[j], starts[j + 1])
            alpha[si, p] = svc.dual_coef_[j - 1, si]
            alpha[sj, p] = svc.dual_coef_[i, sj]
        self.terms_ = _monomials(sv.shape[1], degree)
        coef = np.array(
            [
                math.comb(degree, len(t))
                * coef0 ** (degree - len(t))
                * gamma ** len(t)
                * math.factorial(len(t))
                / math.prod(math.factorial(t.count(f)) for f in set(t))
                for t in self.terms_
            ]
        )
        self.weights_ = (_monomial_rows(np.ascontiguousarray(sv.T), self.terms_) @ alpha) * coef[
            :, None
        ]
        self.intercept_ = np.asarray(svc.intercept_, dtype=float)
        if n_classes == 2:  # sklearn flips binary SVCs (positive = classes_[1]); undo: ovo sign
            self.weights_, self.intercept_ = -self.weights_, -self.intercept_
        self.pairs_ = pairs

    def decision_function(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """One-vs-one decision values (n, n_pairs), as ``SVC.decision_function`` (ovo).

        Sign convention of libsvm: pair (i, j) is positive for class i; for a binary SVC this is
        the negative of sklearn's ``decision_function``.
        """
        x = np.asarray(X, dtype=float)
        mean = self.scaler_.mean_ if self.scaler_ is not None else 0.0
        scale = self.scaler_.scale_ if self.scaler_ is not None else 1.0
        w_t = np.ascontiguousarray(self.weights_.T)
        out = np.empty((len(x), len(self.pairs_)))
        for start in range(0, len(x), CHUNK_ROWS):
            zt = ((x[start : start + CHUNK_ROWS] - mean) / scale).T.copy()
            dec = w_t @ _monomial_rows(zt, self.terms_)
            out[start : start + zt.shape[1]] = dec.T + self.intercept_
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Class by one-vs-one voting, ties to the lowest class index (as libsvm)."""
        return self.classes_[vote(self.decision_function(X), len(self.classes_))]


def ovo(decision: np.ndarray, n_classes: int) -> np.ndarray:
    """Sklearn decision values → (n, n_pairs) in libsvm's sign convention (binary: negated)."""
    dec = np.asarray(decision, dtype=float)
    return -dec.reshape(-1, 1) if n_classes == 2 else dec.reshape(len(dec), -1)


def _pairs(n_classes: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n_classes) for j in range(i + 1, n_classes)]


def vote_table(n_classes: int) -> np.ndarray:
    """Winner of every one-vs-one outcome pattern (bit p set = pair p positive), libsvm's ties."""
    pairs = _pairs(n_classes)
    codes = np.arange(2 ** len(pairs))
    votes = np.zeros((len(codes), n_classes), dtype=np.int64)
    for p, (i, j) in enumerate(pairs):
        win = (codes >> p) & 1
        votes[:, i] += win
        votes[:, j] += 1 - win
    return np.argmax(votes, axis=1)


def vote(decision: np.ndarray, n_classes: int) -> np.ndarray:
    """Class index by one-vs-one majority vote (pair (i, j) votes i when its value is > 0).

    Ties go to the lowest class index, as in libsvm. The outcome pattern of all pairs is packed
    into an integer and looked up in :func:`vote_table` (up to 5 classes).
    """
    pairs = _pairs(n_classes)
    dec_t = np.asarray(decision, dtype=float).T
    if len(pairs) <= 10:
        code = np.zeros(dec_t.shape[1], dtype=np.int64)
        for p in range(len(pairs)):
            code |= (dec_t[p] > 0).astype(np.int64) << p
        return vote_table(n_classes)[code]
    votes = np.zeros((dec_t.shape[1], n_classes), dtype=np.int64)
    for p, (i, j) in enumerate(pairs):
        win = dec_t[p] > 0
        votes[:, i] += win
        votes[:, j] += ~win
    return np.argmax(votes, axis=1)


def pairwise_coupling(
    decision: np.ndarray, prob_a: np.ndarray, prob_b: np.ndarray, n_classes: int
) -> np.ndarray:
    """Class probabilities from one-vs-one decision values (libsvm's Platt + Wu–Lin–Weng coupling).

    Solves ``min pᵀQp`` s.t. ``Σp = 1`` exactly per row (libsvm iterates to a tolerance).
    """
    r = np.full((len(decision), n_classes, n_classes), 0.0)
    p = 0
    for i in range(n_classes):
        for j in range(i + 1, n_classes):
            rij = 1.0 / (1.0 + np.exp(decision[:, p] * prob_a[p] + prob_b[p]))
            rij = np.clip(rij, 1e-7, 1 - 1e-7)
            r[:, i, j], r[:, j, i] = rij, 1 - rij
            p += 1
    q = -r.transpose(0, 2, 1) * r
    diag = (r**2).sum(axis=1) - 0.0
    idx = np.arange(n_classes)
    q[:, idx, idx] = diag
    n = len(decision)
    system = np.zeros((n, n_classes + 1, n_classes + 1))
    system[:, :n_classes, :n_classes] = q
    system[:, :n_classes, n_classes] = 1.0
    system[:, n_classes, :n_classes] = 1.0
    rhs = np.zeros((n, n_classes + 1, 1))
    rhs[:, n_classes, 0] = 1.0
    prob = np.linalg.solve(system, rhs)[:, :n_classes, 0]
    prob = np.clip(prob, 0.0, None)
    return prob / prob.sum(axis=1, keepdims=True)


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
    """

    def __init__(
        self,
        pipeline: Pipeline,
        kernel: str,
        features: Sequence[str],
        prob_a: Sequence[float] | np.ndarray | None = None,
        prob_b: Sequence[float] | np.ndarray | None = None,
        mirror: bool = False,
    ) -> None:
        self.pipeline = pipeline
        self.kernel = kernel
        self.features = tuple(features)
        self.mirror = bool(mirror)
        self.svc_: SVC = pipeline.named_steps["svc"]
        self.classes_ = np.asarray(self.svc_.classes_).astype(str)
        self.prob_a = None if prob_a is None else np.asarray(prob_a, dtype=float)
        self.prob_b = None if prob_b is None else np.asarray(prob_b, dtype=float)
        self.fast_ = PolynomialSVM(pipeline) if self.svc_.kernel in ("linear", "poly") else None

    def embed(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """The model's input embedding of raw states (columns :attr:`features`)."""
        return embed_states(X, self.features, self.mirror)

    def decision_function(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """One-vs-one decision values of raw states (exact closed form where the kernel allows)."""
        x = self.embed(X)
        if self.fast_ is not None:
            return self.fast_.decision_function(x)
        return ovo(self.pipeline.decision_function(x), len(self.classes_))

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Level name of every row (raw states)."""
        x = np.asarray(X, dtype=float)
        if len(self.classes_) == 1:
            return np.full(len(x), self.classes_[0], dtype=object)
        return self.classes_[vote(self.decision_function(x), len(self.classes_))]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Probabilities (n, 4) in :data:`prlp.LEVELS` order (absent levels 0).

        Platt-coupled when fitted with probabilities; otherwise the predicted level gets 1.
        """
        x = np.asarray(X, dtype=float)
        out = np.zeros((len(x), len(LEVELS)))
        column = np.array([LEVELS.index(c) for c in self.classes_])
        if len(self.classes_) > 1 and self.prob_a is not None and self.prob_b is not None:
            dec = self.decision_function(x)
            out[:, column] = pairwise_coupling(dec, self.prob_a, self.prob_b, len(self.classes_))
        else:
            pred = self.predict(x)
            out[np.arange(len(x)), [LEVELS.index(p) for p in pred]] = 1.0
        return out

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
        meta = read_json(Path(directory) / f"{name}.json")
        return cls(
            pipeline,
            meta["kernel"],
            meta["features"],
            meta["prob_a"],
            meta["prob_b"],
            bool(meta.get("mirror_symmetric", False)),  # classifiers saved before the flag: raw
        )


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


def prediction_speed(
    predict: object, x: np.ndarray, rows: int, seed: int, repeats: int = 3
) -> float:
    """Observations per second of ``predict(X)`` on ``rows`` rows, one BLAS thread, best of runs.

    Args:
        predict: Callable taking an (n, d) array.
        x: Source rows, resampled with replacement to ``rows``.
        rows: Rows per timed call.
        seed: Resampling seed.
        repeats: Timed calls; the fastest counts.

    Returns:
        Observations per second.
    """
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(seed)
    batch = x[rng.integers(0, len(x), size=rows)]
    best = float("inf")
    with threadpool_limits(limits=1):
        for _ in range(repeats):
            start = time.perf_counter()
            predict(batch)  # type: ignore[operator]
            best = min(best, time.perf_counter() - start)
    return rows / best
