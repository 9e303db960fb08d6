"""Numpy SVM evaluators (prlp.risk.fast_svm) give SVC's decision values, votes and probabilities."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.svm import SVC
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.risk.classifier import LevelClassifier, make_svm
from prlp.risk.fast_svm import (
    RBFSVM,
    PolynomialSVM,
    closed_form,
    ovo,
    pairwise_coupling,
    vote,
)

STATE = ("x", "y", "vx", "vy", "ttc")


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def _data(seed: int, n: int, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """States with overlapping classes (many support vectors, decision values near 0)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 5)) * [3, 5, 1, 1, 2] + [10, 0, 0, 0, 5]
    score = x[:, 0] / 3 + 0.5 * x[:, 1] / 5 + x[:, 4] / 2 + rng.normal(0, 0.7, n)
    y = np.digitize(score, np.quantile(score, np.linspace(0, 1, n_classes + 1)[1:-1]))
    return x, np.asarray(LEVELS)[y]


def _probe(seed: int, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(seed + 100)
    return rng.normal(size=(n, 5)) * [4, 6, 1.5, 1.5, 3] + [10, 0, 0, 0, 5]


@pytest.mark.parametrize("n_classes", [2, 3, 4])
@pytest.mark.parametrize("kernel", ["gaussian", "linear"])
@pytest.mark.parametrize("seed", [0, 1])
def test_pipeline_decision_values_and_votes_equal_svc(
    kernel: str, n_classes: int, seed: int
) -> None:
    x, y = _data(seed, 600, n_classes)
    pipe = make_svm(kernel, 10.0, 5, seed).fit(x, y)
    fast = closed_form(pipe)
    assert isinstance(fast, RBFSVM if kernel == "gaussian" else PolynomialSVM)
    probe = np.vstack([_probe(seed), x[:200]])  # support vectors themselves: K = 1 exactly
    ref = ovo(pipe.decision_function(probe), n_classes)
    got = fast.decision_function(probe)
    assert got.shape == (len(probe), n_classes * (n_classes - 1) // 2)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)
    assert np.array_equal(fast.predict(probe), pipe.predict(probe))


@given(
    gamma=st.floats(0.01, 3.0),
    c=st.floats(0.1, 100.0),
    seed=st.integers(0, 2**16),
)
def test_bare_rbf_svc_any_gamma(gamma: float, c: float, seed: int) -> None:
    x, y = _data(seed, 150, 3)
    z = (x - x.mean(0)) / x.std(0)
    svc = SVC(kernel="rbf", gamma=gamma, C=c, decision_function_shape="ovo").fit(z, y)
    fast = RBFSVM(svc)
    probe = (_probe(seed, 100) - x.mean(0)) / x.std(0)
    np.testing.assert_allclose(
        fast.decision_function(probe), svc.decision_function(probe), rtol=1e-9, atol=1e-9
    )
    assert np.array_equal(fast.predict(probe), svc.predict(probe))


def test_binary_sign_is_libsvm_and_chunks_join() -> None:
    x, y = _data(3, 300, 2)
    svc = SVC(kernel="rbf", gamma=0.2, C=1.0).fit(x / 5, y)
    fast = RBFSVM(svc)
    probe = _probe(3, 40_000) / 5  # more rows than one CHUNK_ROWS block
    dec = fast.decision_function(probe)
    np.testing.assert_allclose(dec[:, 0], -svc.decision_function(probe), rtol=1e-9, atol=1e-9)
    assert np.array_equal(fast.predict(probe), svc.predict(probe))


def test_rbf_far_rows_do_not_overflow() -> None:
    """Rows far from every support vector take the unfactored form (no inf · 0)."""
    x, y = _data(6, 300, 3)
    pipe = make_svm("gaussian", 10.0, 5, 0).fit(x, y)
    fast = RBFSVM(pipe)
    probe = _probe(6, 64)
    probe[::3] *= [1e3, -1e3, 1, 1, 1]  # γ|z|² in the hundreds of thousands
    probe[1::3] *= [8, 5, 1, 1, 1]  # factored, γ|z|² ~ 100: exp(2γ z·s − γ|s|²) ~ e^100
    znorm = fast.gamma_ * (((probe - fast._mean) / fast._scale) ** 2).sum(axis=1)
    assert (znorm[::3] > 300).all() and (znorm[1::3] < 300).all() and (znorm[1::3] > 200).any()
    dec = fast.decision_function(probe)
    assert np.isfinite(dec).all()
    ref = ovo(pipe.decision_function(probe), 3)
    np.testing.assert_allclose(dec, ref, rtol=1e-9, atol=1e-9)
    assert np.array_equal(fast.predict(probe), pipe.predict(probe))


def test_rbf_refuses_other_kernels() -> None:
    x, y = _data(0, 200, 3)
    with pytest.raises(ValueError, match="rbf"):
        RBFSVM(make_svm("cubic", 1.0, 5, 0).fit(x, y))
    assert closed_form(SVC(kernel="sigmoid").fit(x, y)) is None


@pytest.mark.parametrize("kernel", ["gaussian", "cubic", "linear"])
@pytest.mark.parametrize("platt", [True, False])
def test_one_pass_equals_predict_and_predict_proba(kernel: str, platt: bool) -> None:
    x, y = _data(4, 500, 4)
    pipe = make_svm(kernel, 10.0, 5, 0).fit(x, y)
    n_pairs = 6
    prob_a = np.linspace(-2.0, -0.5, n_pairs) if platt else None
    prob_b = np.linspace(-0.2, 0.2, n_pairs) if platt else None
    clf = LevelClassifier(pipe, kernel, STATE, prob_a, prob_b)
    probe = _probe(4)
    levels, proba = clf.predict_with_proba(probe)
    assert np.array_equal(levels, clf.predict(probe))
    assert np.array_equal(proba, clf.predict_proba(probe))
    # the numpy path reproduces the sklearn path: levels exactly, probabilities to rounding
    assert np.array_equal(levels, pipe.predict(probe))
    column = [LEVELS.index(c) for c in clf.classes_]
    if platt:
        assert prob_a is not None and prob_b is not None
        ref = pairwise_coupling(ovo(pipe.decision_function(probe), 4), prob_a, prob_b, 4)
        np.testing.assert_allclose(proba[:, column], ref, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    else:
        assert np.array_equal(np.asarray(LEVELS)[proba.argmax(axis=1)], levels)
        assert np.array_equal(proba.sum(axis=1), np.ones(len(probe)))


def test_vote_ties_and_binary() -> None:
    # (0,1)→0, (0,2)→2, (1,2)→1: every class one vote, the tie goes to class 0
    assert vote(np.array([[1.0, -1.0, 1.0], [-1.0, -1.0, -1.0]]), 3).tolist() == [0, 2]
    assert vote(np.array([[0.5], [-0.5], [0.0]]), 2).tolist() == [0, 1, 1]


def test_gaussian_classifier_saved_and_loaded_uses_numpy_path(tmp_path: Path) -> None:
    x, y = _data(5, 400, 3)
    pipe = make_svm("gaussian", 10.0, 5, 0).fit(x, y)
    clf = LevelClassifier(pipe, "gaussian", STATE, [-1.0, -1.0, -1.0], [0.0, 0.0, 0.0])
    clf.save(tmp_path, "phi")
    loaded = LevelClassifier.load(tmp_path, "phi")
    assert isinstance(loaded.evaluator_, RBFSVM)
    assert loaded.fast_ is None  # the polynomial expansion only (training.prediction_cost)
    probe = _probe(5)
    assert np.array_equal(loaded.predict(probe), clf.predict(probe))
    assert np.array_equal(loaded.predict_proba(probe), clf.predict_proba(probe))
