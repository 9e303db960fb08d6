"""Clustering of feature states: estimator conventions, exact vs approximate, K/method rule."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score
from threadpoolctl import threadpool_limits

from prlp.risk.clustering import RiskClusterer
from prlp.risk.selection import elbow, information_criteria, select, sweep


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """One BLAS/OpenMP thread: spinning worker threads are many times slower on a busy machine."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def blobs() -> tuple[np.ndarray, np.ndarray]:
    x, y = make_blobs(n_samples=600, centers=4, n_features=5, cluster_std=1.0, random_state=3)
    return x * [3, 5, 1, 1, 2] + [10, 0, 0, 0, 5], y


@pytest.mark.parametrize("method", ["kpca_kmc", "sc"])
def test_estimator_conventions(method: str, blobs: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = blobs
    est = RiskClusterer(n_clusters=4, method=method, random_state=1)
    params = est.get_params()
    assert clone(est).get_params() == params
    assert est.set_params(**params) is est
    assert est.fit(x) is est
    assert est.labels_.shape == (len(x),)
    assert est.centroids_.shape == (4, 5)
    assert not est.approximate_
    assert adjusted_rand_score(y, est.labels_) > 0.9
    # out-of-sample predictions agree with the training labels on the training states
    assert adjusted_rand_score(est.labels_, est.predict(x)) > 0.9
    assert not hasattr(RiskClusterer(), "labels_")


@pytest.mark.parametrize("method", ["kpca_kmc", "sc"])
def test_approximation_agrees_with_exact(method: str, blobs: tuple[np.ndarray, np.ndarray]) -> None:
    x, _ = blobs
    exact = RiskClusterer(4, method=method, random_state=0).fit(x)
    approx = RiskClusterer(
        4, method=method, exact_max_states=250, nystrom_components=100, random_state=0
    ).fit(x)
    assert approx.approximate_ and not exact.approximate_
    assert adjusted_rand_score(exact.labels_, approx.labels_) > 0.9


def test_fit_is_deterministic(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    x, _ = blobs
    a = RiskClusterer(4, random_state=5).fit(x).labels_
    b = RiskClusterer(4, random_state=5).fit(x).labels_
    assert np.array_equal(a, b)


def test_sweep_table_and_selection(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    x, _ = blobs
    result = sweep(x[:300], range(2, 7), silhouette_sample=300, random_state=0)
    table = result.table
    assert set(table.method) == {"kpca_kmc", "sc"}
    assert sorted(table.k.unique()) == [2, 3, 4, 5, 6]
    assert table[["aic", "bic", "silhouette", "silhouette_std"]].notna().all().all()
    free = select(result, k=None, method="auto")
    assert free.k == 4  # four well separated blobs
    assert free.method in {"kpca_kmc", "sc"}
    pinned = select(result, k=3, method="sc")
    assert (pinned.k, pinned.method) == (3, "sc")
    assert "pinned" in pinned.k_reason


def test_information_criteria_forms() -> None:
    ic = information_criteria(total_sse=100.0, m=1000, n=5, k=4)
    assert ic["aic_paper"] == pytest.approx(100 + 2 * 4 * 5)
    assert ic["bic_paper"] == pytest.approx(100 + np.log(1000) * 20)
    assert ic["bic"] - ic["aic"] == pytest.approx((np.log(1000) - 2) * 20)
    assert ic["aic"] == pytest.approx(5000 * np.log(100 / 5000) + 40)


def test_elbow_finds_the_knee() -> None:
    assert elbow([2, 3, 4, 5, 6, 7, 8], [100, 60, 20, 17, 15, 13, 12]) == 4


def test_degenerate_partition_loses_the_method_choice() -> None:
    import pandas as pd

    from prlp.risk.selection import SweepResult

    rows = [
        {
            "method": m,
            "k": k,
            "sse": 10.0 / k,
            "bic": -float(k),
            "silhouette_std": s,
            "min_share": sh,
        }
        for k in (2, 3, 4)
        for m, s, sh in (("kpca_kmc", 0.3, 0.15), ("sc", 0.6, 0.001))
    ]
    result = SweepResult(pd.DataFrame(rows), 1000, False, {})
    chosen = select(result, k=4)
    assert chosen.method == "kpca_kmc"
    assert "degenerate" in chosen.method_reason
    assert select(result, k=4, min_share=0.0).method == "sc"


def test_per_point_silhouettes_of_a_collapsed_partition_are_nan(tmp_path) -> None:
    from prlp.report.risk_plots import plot_silhouettes
    from prlp.risk.selection import cluster_silhouettes

    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3))
    collapsed = np.zeros(50, dtype=int)  # a method that found one cluster at this K
    values, labels = cluster_silhouettes(points, collapsed, sample=30, seed=1)
    assert len(values) == 30 and np.isnan(values).all() and (labels == 0).all()
    split = (points[:, 0] > 0).astype(int)
    values, _ = cluster_silhouettes(points, split, sample=30, seed=1)
    assert np.isfinite(values).all()
    out = plot_silhouettes({"sc": (np.full(30, np.nan), labels), "kpca_kmc": (values, _)},
                           tmp_path / "s.png")  # fmt: skip
    assert out.exists()
