"""SVM classifiers: exact closed-form polynomial evaluation, voting, probabilities, skops I/O."""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sklearn.svm import SVC
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.errors import InputError
from prlp.risk.classifier import LevelClassifier, make_svm
from prlp.risk.fast_svm import PolynomialSVM, vote, vote_table
from prlp.risk.training import classifier_study, fit_classifier


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """One BLAS/OpenMP thread: spinning worker threads are many times slower on a busy machine."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(800, 5)) * [3, 5, 1, 1, 2] + [10, 0, 0, 0, 5]
    code = (x[:, 0] > 10).astype(int) * 2 + (x[:, 4] + 0.3 * x[:, 2] > 5)
    return x, np.asarray(LEVELS)[code]


@pytest.mark.parametrize("kernel", ["linear", "quadratic", "cubic"])
def test_closed_form_equals_svc(kernel: str, data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    pipe = make_svm(kernel, 10.0, 5, 0).fit(x, y)
    fast = PolynomialSVM(pipe)
    probe = np.random.default_rng(1).normal(size=(500, 5)) * 4 + [10, 0, 0, 0, 5]
    np.testing.assert_allclose(
        fast.decision_function(probe), pipe.decision_function(probe), rtol=1e-9, atol=1e-9
    )
    assert np.array_equal(fast.predict(probe), pipe.predict(probe))


def test_closed_form_binary_and_bare_svc(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    y2 = np.where(np.isin(y, LEVELS[:2]), "a", "b")
    svc = SVC(kernel="poly", degree=3, coef0=0.5, gamma=0.3, C=1.0).fit(x / 5, y2)
    fast = PolynomialSVM(svc)
    assert np.array_equal(fast.predict(x / 5), svc.predict(x / 5))
    # libsvm sign: positive = first class, i.e. minus sklearn's binary decision function
    np.testing.assert_allclose(fast.decision_function(x / 5)[:, 0], -svc.decision_function(x / 5))


def test_gaussian_has_no_closed_form(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    with pytest.raises(ValueError, match="closed form"):
        PolynomialSVM(make_svm("gaussian", 1.0, 5, 0).fit(x, y))


def test_vote_ties_go_to_lowest_class() -> None:
    table = vote_table(3)
    # 0b001: (0,1)→0, (0,2)→2, (1,2)→2 ⇒ 2.  0b101: (0,1)→0, (0,2)→2, (1,2)→1: a tie ⇒ 0
    assert table[0b001] == 2
    assert table[0b101] == 0
    dec = np.array([[1.0, -1.0, 1.0]])
    assert vote(dec, 3).tolist() == [0]


def test_study_fit_save_load(tmp_path: Path, data: tuple[np.ndarray, np.ndarray]) -> None:
    from prlp.config import ClassifierParams

    x, y = data
    params = ClassifierParams(kernels=["linear", "quadratic"], speed_rows=2000, folds=3)
    results, best, clf = classifier_study(x, y, params, 0, ("x", "y", "vx", "vy", "ttc"))
    assert set(results) == {"linear", "quadratic"}
    assert all(0.8 < r.accuracy <= 1 for r in results.values())
    assert best in results
    proba = clf.predict_proba(x)
    assert proba.shape == (len(x), 4)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    # probabilities agree with the vote on most rows
    assert np.mean(np.asarray(LEVELS)[proba.argmax(axis=1)] == clf.predict(x)) > 0.95
    clf.save(tmp_path, "phi_all")
    loaded = LevelClassifier.load(tmp_path, "phi_all")
    assert np.array_equal(loaded.predict(x), clf.predict(x))
    assert np.array_equal(loaded.predict_proba(x), proba)
    with zipfile.ZipFile(tmp_path / "phi_all.skops") as zf:  # skops, not pickle
        assert "schema.json" in zf.namelist()
    first = (tmp_path / "phi_all.skops").read_bytes()
    clf.save(tmp_path, "phi_all")
    assert (tmp_path / "phi_all.skops").read_bytes() == first  # byte-deterministic (DVC)


def test_load_refuses_untrusted_types(tmp_path: Path, data: tuple[np.ndarray, np.ndarray]) -> None:
    import skops.io as sio
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import FunctionTransformer

    x, y = data
    clf = fit_classifier(x, y, "linear", _params(), 0, tuple("abcde"))
    clf.save(tmp_path, "phi")
    evil = Pipeline([("scale", FunctionTransformer(np.exp)), ("svc", clf.svc_)])
    sio.dump(evil, tmp_path / "phi.skops")
    with pytest.raises(InputError, match="untrusted"):
        LevelClassifier.load(tmp_path, "phi")


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"kernel": None}, "'kernel'"),
        ({"features": "x"}, "'features'"),
        ({"prob_a": [1.0]}, "'prob_a' must hold 6 numbers"),
        ({"prob_b": None}, "come together"),
    ],
)
def test_a_malformed_classifier_description_is_named(
    tmp_path: Path, data: tuple[np.ndarray, np.ndarray], change: dict, named: str
) -> None:
    import json

    x, y = data
    clf = fit_classifier(x, y, "linear", _params(), 0, ("x", "y", "vx", "vy", "ttc"), platt=True)
    clf.save(tmp_path, "phi")
    sidecar = tmp_path / "phi.json"
    meta = json.loads(sidecar.read_text())
    assert len(meta["prob_a"]) == 6  # four levels: six one-vs-one pairs
    sidecar.write_text(json.dumps({**meta, **change}))
    with pytest.raises(InputError, match=named) as info:
        LevelClassifier.load(tmp_path, "phi")
    assert str(sidecar) in str(info.value)


def _params():
    from prlp.config import ClassifierParams

    return ClassifierParams()


def test_grouped_study_keeps_every_fold_and_never_splits_a_scene(
    data: tuple[np.ndarray, np.ndarray],
) -> None:
    from prlp.config import ClassifierParams

    x, y = data
    groups = np.arange(len(y)) % 6  # six "scenes"
    params = ClassifierParams(kernels=["linear"], speed_rows=1000, folds=3)
    results, _, clf = classifier_study(x, y, params, 0, tuple("abcde"), groups=groups, repeats=2)
    folds = results["linear"].folds
    assert folds is not None and len(folds["values"]) == 3 * 2
    assert results["linear"].accuracy == pytest.approx(folds["mean"])
    assert folds["min"] <= folds["mean"] <= folds["max"]
    assert clf.prob_a is not None  # Platt from out-of-fold decisions of the first repeat
    # fewer scenes than folds is refused by the protocol
    with pytest.raises(InputError, match="group"):
        classifier_study(x, y, params, 0, tuple("abcde"), groups=np.zeros(len(y)), repeats=1)
