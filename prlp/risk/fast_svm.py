"""Exact numpy evaluators of fitted ``SVC`` pipelines, one-vs-one voting and Platt coupling.

scikit-learn's ``SVC`` pays a large fixed cost per call (libsvm's per-row kernel loop): 11.6 ms
for 100 states against 710 support vectors where one numpy kernel matrix takes under 1 ms. The
evaluators here give the same one-vs-one decision values as ``SVC.decision_function`` (ovo, in
libsvm's sign convention) up to float rounding, in a few matrix operations:

* :class:`PolynomialSVM` (linear and polynomial kernels): expanding ``(γ x·s + c0)^d`` by the
  multinomial theorem turns ``Σ_i α_i K(x, s_i)`` into a weighted sum of the monomials of ``x`` up
  to degree d, so every pairwise decision function is one matrix product of the monomial features
  with a precomputed weight matrix, independent of the number of support vectors.
* :class:`RBFSVM` (Gaussian kernel): ``K = exp(2γ z·s − γ|z|² − γ|s|²)`` from one matrix product
  with the (pre-scaled) support vectors, then one product with the per-pair dual coefficients.

:func:`closed_form` picks the evaluator of a fitted pipeline; :func:`vote` and
:func:`pairwise_coupling` turn decision values into classes and probabilities as libsvm does.
"""

from __future__ import annotations

import math
from itertools import combinations_with_replacement

import numpy as np
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

__all__ = [
    "CHUNK_ROWS",
    "RBFSVM",
    "PolynomialSVM",
    "closed_form",
    "ovo",
    "pairwise_coupling",
    "vote",
    "vote_table",
]

CHUNK_ROWS = 16_384
"""Rows per block of the polynomial evaluator (bounds the temporary monomial matrix)."""
RBF_BLOCK_ELEMENTS = 32_768
"""Kernel values per block of the Gaussian evaluator (256 KiB: the block stays in cache)."""
RBF_SPLIT_LIMIT = 300.0
"""Largest ``γ|z|²`` evaluated in factored form (``exp(2γ z·s − γ|s|²) ≤ exp(γ|z|²)`` then stays
far below float64 overflow, ``exp(709)``)."""


def _pairs(n_classes: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n_classes) for j in range(i + 1, n_classes)]


def _split(pipeline: Pipeline | SVC) -> tuple[StandardScaler | None, SVC]:
    if isinstance(pipeline, Pipeline):
        return pipeline.named_steps["scale"], pipeline.named_steps["svc"]
    return None, pipeline


def _pair_coefficients(svc: SVC) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Dual coefficients ``(n_SV, n_pairs)`` and intercepts of every one-vs-one pair.

    Column ``p`` holds the coefficients of pair ``(i, j)``'s decision function on the support
    vectors of classes i and j (zero elsewhere); the signs are libsvm's (positive = class i),
    i.e. sklearn's flip of binary SVCs is undone.
    """
    n_classes = len(svc.classes_)
    starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
    pairs = _pairs(n_classes)
    alpha = np.zeros((len(svc.support_vectors_), len(pairs)))
    for p, (i, j) in enumerate(pairs):
        si, sj = slice(starts[i], starts[i + 1]), slice(starts[j], starts[j + 1])
        alpha[si, p] = svc.dual_coef_[j - 1, si]
        alpha[sj, p] = svc.dual_coef_[i, sj]
    intercept = np.asarray(svc.intercept_, dtype=float)
    if n_classes == 2:  # sklearn flips binary SVCs (positive = classes_[1]); undo: ovo sign
        alpha, intercept = -alpha, -intercept
    return alpha, intercept, pairs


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
        self.scaler_, svc = _split(pipeline)
        if svc.kernel == "linear":
            degree, gamma, coef0 = 1, 1.0, 0.0
        elif svc.kernel == "poly":
            degree, gamma, coef0 = int(svc.degree), float(svc._gamma), float(svc.coef0)
        else:
            raise ValueError(f"no closed form for kernel {svc.kernel!r}")
        self.classes_ = svc.classes_
        alpha, self.intercept_, self.pairs_ = _pair_coefficients(svc)
        sv = svc.support_vectors_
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
        self._w_t = np.ascontiguousarray(self.weights_.T)
        self._mean = self.scaler_.mean_ if self.scaler_ is not None else 0.0
        self._scale = self.scaler_.scale_ if self.scaler_ is not None else 1.0

    def decision_function(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """One-vs-one decision values (n, n_pairs), as ``SVC.decision_function`` (ovo).

        Sign convention of libsvm: pair (i, j) is positive for class i; for a binary SVC this is
        the negative of sklearn's ``decision_function``.
        """
        x = np.asarray(X, dtype=float)
        out = np.empty((len(x), len(self.pairs_)))
        for start in range(0, len(x), CHUNK_ROWS):
            zt = ((x[start : start + CHUNK_ROWS] - self._mean) / self._scale).T.copy()
            dec = self._w_t @ _monomial_rows(zt, self.terms_)
            out[start : start + zt.shape[1]] = dec.T + self.intercept_
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Class by one-vs-one voting, ties to the lowest class index (as libsvm)."""
        return self.classes_[vote(self.decision_function(X), len(self.classes_))]


class RBFSVM:
    """Exact decision function of a fitted Gaussian-kernel ``SVC`` in numpy.

    ``K(z, s) = exp(−γ |z − s|²) = exp(2γ z·s − γ|s|²) · exp(−γ|z|²)`` on standardised inputs
    ``z``: the first factor of a whole block is one matrix product of ``[z, 1]`` with the support
    vectors stacked over ``−γ|s|²`` followed by one ``exp``, and the second factor, constant per
    row, scales the decision values after the product with the per-pair dual coefficients.
    Rows are evaluated in blocks of :data:`RBF_BLOCK_ELEMENTS` kernel values (cache-sized)
    (the whole step is memory-bound otherwise). Rows far from every support vector
    (``γ|z|² >`` :data:`RBF_SPLIT_LIMIT`, where the first factor could overflow) take the
    unfactored form ``exp(2γ z·s − γ|s|² − γ|z|²)``.

    Args:
        pipeline: A fitted ``make_svm`` pipeline (or a bare SVC) with the ``rbf`` kernel.

    Attributes:
        classes_: The SVC's classes.
        n_support_vectors_: Support vectors the kernel is evaluated against.
    """

    def __init__(self, pipeline: Pipeline | SVC) -> None:
        self.scaler_, svc = _split(pipeline)
        if svc.kernel != "rbf":
            raise ValueError(f"RBFSVM needs the rbf kernel, got {svc.kernel!r}")
        self.classes_ = svc.classes_
        self.alpha_, self.intercept_, self.pairs_ = _pair_coefficients(svc)
        sv = np.asarray(svc.support_vectors_, dtype=float)
        self.gamma_ = float(svc._gamma)
        self.n_support_vectors_ = len(sv)
        # (d + 1, n_SV): rows 2γ s, last row −γ|s|²; [z, 1] @ this = 2γ z·s − γ|s|²
        self._sv_aug = np.ascontiguousarray(
            np.vstack([(2.0 * self.gamma_) * sv.T, -self.gamma_ * np.einsum("ij,ij->i", sv, sv)])
        )
        self._mean = self.scaler_.mean_ if self.scaler_ is not None else 0.0
        self._scale = self.scaler_.scale_ if self.scaler_ is not None else 1.0

    def decision_function(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """One-vs-one decision values (n, n_pairs) in libsvm's sign convention (as ovo)."""
        x = np.asarray(X, dtype=float).reshape(len(X), -1)
        n, d = x.shape
        z = np.empty((n, d + 1))
        np.divide(x - self._mean, self._scale, out=z[:, :d])
        z[:, d] = 1.0
        znorm = self.gamma_ * np.einsum("ij,ij->i", z[:, :d], z[:, :d])  # γ|z|²
        far = znorm > RBF_SPLIT_LIMIT
        any_far = bool(far.any())
        out = np.empty((n, len(self.pairs_)))
        block = max(8, RBF_BLOCK_ELEMENTS // max(self.n_support_vectors_, 1))
        for start in range(0, n, block):
            rows = slice(start, start + block)
            k = z[rows] @ self._sv_aug
            if any_far and far[rows].any():  # |z − s|² ≥ 0: rounding must not push K above 1
                here = far[rows]
                k[here] = np.minimum(k[here] - znorm[rows][here, None], 0.0)
            np.exp(k, out=k)
            np.matmul(k, self.alpha_, out=out[rows])
        out *= (np.where(far, 1.0, np.exp(-znorm)) if any_far else np.exp(-znorm))[:, None]
        out += self.intercept_
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """Class by one-vs-one voting, ties to the lowest class index (as libsvm)."""
        return self.classes_[vote(self.decision_function(X), len(self.classes_))]


def closed_form(pipeline: Pipeline | SVC) -> PolynomialSVM | RBFSVM | None:
    """The numpy evaluator of a fitted SVC pipeline, or None for a kernel without one."""
    kernel = _split(pipeline)[1].kernel
    if kernel in ("linear", "poly"):
        return PolynomialSVM(pipeline)
    if kernel == "rbf":
        return RBFSVM(pipeline)
    return None


def ovo(decision: np.ndarray, n_classes: int) -> np.ndarray:
    """Sklearn decision values → (n, n_pairs) in libsvm's sign convention (binary: negated)."""
    dec = np.asarray(decision, dtype=float)
    return -dec.reshape(-1, 1) if n_classes == 2 else dec.reshape(len(dec), -1)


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


_VOTE_TABLES: dict[int, np.ndarray] = {}


def vote(decision: np.ndarray, n_classes: int) -> np.ndarray:
    """Class index by one-vs-one majority vote (pair (i, j) votes i when its value is > 0).

    Ties go to the lowest class index, as in libsvm. The outcome pattern of all pairs is packed
    into an integer and looked up in :func:`vote_table` (up to 5 classes; tables are cached).
    """
    pairs = _pairs(n_classes)
    dec = np.asarray(decision, dtype=float)
    if len(pairs) <= 10:
        table = _VOTE_TABLES.get(n_classes)
        if table is None:
            table = _VOTE_TABLES.setdefault(n_classes, vote_table(n_classes))
        weights = np.left_shift(1, np.arange(len(pairs), dtype=np.int64))
        code = (dec > 0).astype(np.int64) @ weights
        return table[code]
    dec_t = dec.T
    votes = np.zeros((dec_t.shape[1], n_classes), dtype=np.int64)
    for p, (i, j) in enumerate(pairs):
        win = dec_t[p] > 0
        votes[:, i] += win
        votes[:, j] += ~win
    return np.argmax(votes, axis=1)


def _pair_index(n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    index = _PAIR_INDEX.get(n_classes)
    if index is None:
        pairs = _pairs(n_classes)
        index = (np.array([i for i, _ in pairs], dtype=np.int64),
                 np.array([j for _, j in pairs], dtype=np.int64))  # fmt: skip
        _PAIR_INDEX[n_classes] = index
    return index


_PAIR_INDEX: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def pairwise_coupling(
    decision: np.ndarray, prob_a: np.ndarray, prob_b: np.ndarray, n_classes: int
) -> np.ndarray:
    """Class probabilities from one-vs-one decision values (libsvm's Platt + Wu–Lin–Weng coupling).

    Solves ``min pᵀQp`` s.t. ``Σp = 1`` exactly per row (libsvm iterates to a tolerance).
    """
    decision = np.asarray(decision, dtype=float).reshape(len(decision), -1)
    n, k = len(decision), n_classes
    ii, jj = _pair_index(k)
    with np.errstate(over="ignore"):  # exp overflow → r = 0, clipped below: intended
        pair_r = 1.0 / (1.0 + np.exp(decision * prob_a + prob_b))
    pair_r = np.minimum(np.maximum(pair_r, 1e-7), 1 - 1e-7)
    r = np.zeros((n, k, k))
    r[:, ii, jj] = pair_r
    r[:, jj, ii] = 1 - pair_r
    system = np.zeros((n, k + 1, k + 1))
    q = system[:, :k, :k]
    np.multiply(-r.transpose(0, 2, 1), r, out=q)
    idx = np.arange(k)
    q[:, idx, idx] = (r * r).sum(axis=1)
    system[:, :k, k] = 1.0
    system[:, k, :k] = 1.0
    rhs = np.zeros((n, k + 1, 1))
    rhs[:, k, 0] = 1.0
    prob = np.maximum(np.linalg.solve(system, rhs)[:, :k, 0], 0.0)
    return prob / prob.sum(axis=1, keepdims=True)
