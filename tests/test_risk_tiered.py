"""Tiered clustering (prlp.risk.tiered), naming-first method choice, Alert's relative guard."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from threadpoolctl import threadpool_limits

from prlp.config import ClusteringParams, NamingParams
from prlp.risk.level_model import fit_level_model
from prlp.risk.levels import discover_levels
from prlp.risk.naming import check_names, name_clusters
from prlp.risk.selection import Candidate, choose_method
from prlp.risk.tiered import TieredClusterer, two_means_split


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def _states(seed: int, n: int = 1200) -> np.ndarray:
    """A 2 x 2 world where low-TTC states are a minority (20 %) and safe ones spread in space.

    Columns x, y, vx, vy, ttc. Safe: TTC 8.5-10 s, half near (x 3-11 m), half far (x 19-30 m),
    lateral spread +-12 m. Risky: near and closing (x 4-9 m, TTC 1-3 s) and farther, faster
    (x 16-22 m, TTC 2.5-4.5 s), 10 % each.
    """
    rng = np.random.default_rng(seed)
    n_low = n // 10
    m = n - 2 * n_low
    safe_x = np.where(np.arange(m) % 2 == 0, rng.uniform(3, 11, m), rng.uniform(19, 30, m))
    safe = np.column_stack(
        [
            safe_x,
            rng.uniform(-12, 12, m),
            rng.normal(-1, 0.3, m),
            rng.normal(0, 0.5, m),
            rng.uniform(8.5, 10, m),
        ]
    )

    def risky(x: tuple[float, float], vx: float, ttc: tuple[float, float]) -> np.ndarray:
        return np.column_stack(
            [
                rng.uniform(*x, n_low),
                rng.uniform(-2, 2, n_low),
                rng.normal(vx, 0.3, n_low),
                rng.normal(0, 0.5, n_low),
                rng.uniform(*ttc, n_low),
            ]
        )

    return np.vstack([safe, risky((4, 9), -4, (1, 3)), risky((16, 22), -6, (2.5, 4.5))])


def _table(states: np.ndarray) -> pd.DataFrame:
    df = pd.DataFrame(states, columns=["x", "y", "vx", "vy", "ttc"])
    rows = np.arange(len(df))
    return df.assign(
        track_id=[f"t{i // 10}" for i in rows],
        frame=rows % 10,
        scene=[f"s{i // 100}" for i in rows],
    )


def test_two_means_split_is_the_exact_1d_optimum() -> None:
    values = np.random.default_rng(3).gamma(2.0, 2.0, 300)
    split = two_means_split(values)
    v = np.sort(values)
    best = min(
        range(1, len(v)),
        key=lambda i: ((v[:i] - v[:i].mean()) ** 2).sum() + ((v[i:] - v[i:].mean()) ** 2).sum(),
    )
    assert split == pytest.approx((v[:best].mean() + v[best:].mean()) / 2)
    assert (values <= split).sum() == best  # the midpoint separates the optimal groups
    assert two_means_split([1.0, 1.2, 1.4, 9.0, 9.5, 10.0]) == pytest.approx((1.2 + 9.5) / 2)
    with pytest.raises(ValueError, match="distinct"):
        two_means_split([2.0, 2.0, 2.0])


def test_estimator_contract_and_determinism() -> None:
    x = _states(0, 600)
    est = TieredClusterer(n_clusters=4, random_state=1)
    assert not hasattr(est, "labels_")
    assert clone(est).get_params() == est.get_params()
    assert est.fit(x) is est
    assert est.labels_.shape == (len(x),)
    assert set(np.unique(est.labels_)) == {0, 1, 2, 3}
    assert est.tier_clusters_ == (2, 2)
    assert est.centroids_.shape == (4, 5)
    low = x[:, 4] <= est.threshold_
    assert np.all(est.labels_[low] < 2) and np.all(est.labels_[~low] >= 2)
    assert 4.5 < est.threshold_ < 8.5  # learned between the tiers, not a naming threshold
    again = TieredClusterer(n_clusters=4, random_state=1).fit(x)
    assert np.array_equal(again.labels_, est.labels_)
    with pytest.raises(ValueError, match="n_clusters"):
        TieredClusterer(n_clusters=1).fit(x)


def test_out_of_sample_predict_follows_tier_then_centre() -> None:
    x = _states(1, 600)
    est = TieredClusterer(n_clusters=4, random_state=0).fit(x)
    assert np.mean(est.predict(x) == est.labels_) > 0.99
    new = _states(2, 600)
    pred = est.predict(new)
    low = new[:, 4] <= est.threshold_
    assert np.all(pred[low] < 2) and np.all(pred[~low] >= 2)
    # a state just below the split goes to the low tier whatever its position
    probe = np.array([[25.0, 8.0, -1.0, 0.0, est.threshold_ - 1e-6]])
    assert est.predict(probe)[0] < 2


def test_auto_picks_a_candidate_that_names_all_levels_with_a_reason() -> None:
    features = _table(_states(1))
    params = ClusteringParams(k_min=4, k_max=4, stability_resamples=0)
    found = discover_levels(features, params, 0, naming=NamingParams())
    cands = found.naming["candidates"]
    assert set(cands) == {"kpca_kmc", "sc", "tiered"}
    assert cands["kpca_kmc"]["missing"]  # KMeans on the whole state finds one low-TTC cluster
    assert cands["tiered"]["naming_ok"] and cands["tiered"]["missing"] == []
    assert cands[found.selection.method]["naming_ok"]
    assert found.naming["ok"] and found.naming["missing"] == []
    reason = found.describe()["method_reason"]
    assert "kpca_kmc" in reason and "missing" in reason and "names all four" in reason
    pinned = discover_levels(
        features, params.model_copy(update={"method": "kpca_kmc"}), 0, naming=NamingParams()
    )
    assert not pinned.naming["ok"]  # the paper's method alone misses a level here
    levels = found.describe()["levels"]
    assert levels["Dangerous"]["ttc"] == min(v["ttc"] for v in levels.values())


def test_tiered_level_model_labels_test_states_out_of_sample() -> None:
    params = ClusteringParams(method="tiered")
    train, test = _states(4), _states(5)
    model = fit_level_model(train, params, 4, "tiered", 0, NamingParams())
    assert isinstance(model.clusterer, TieredClusterer)
    assert model.missing == []
    levels = model.predict(test).astype(str)
    risky = test[:, 4] <= model.clusterer.threshold_
    assert set(levels[risky]) <= {"Dangerous", "Alert"}
    assert set(levels[~risky]) <= {"Jointly Safe", "Independently Safe"}
    ttc_only = fit_level_model(train, params, 4, "tiered", 0, NamingParams(), columns=[4])
    assert isinstance(ttc_only.clusterer, TieredClusterer)
    assert len(set(ttc_only.predict(test).astype(str))) >= 2


def test_method_rule_naming_first_then_silhouette() -> None:
    cands = {
        "kpca_kmc": Candidate(0.40, 0.2, ["Dangerous"]),
        "sc": Candidate(0.50, 0.001, []),
        "tiered": Candidate(0.30, 0.1, []),
    }
    best, why = choose_method(cands, 0.02)
    assert best == "tiered"  # kpca_kmc misses a level, sc is degenerate
    assert "kpca_kmc: silhouette 0.400, missing Dangerous" in why
    assert "degenerate" in why
    best, why = choose_method({**cands, "sc": Candidate(0.50, 0.1, [])}, 0.02)
    assert best == "sc" and why.startswith("higher standardised-space silhouette")
    none = {m: Candidate(s, 0.2, ["Alert"]) for m, s in (("kpca_kmc", 0.3), ("tiered", 0.2))}
    best, why = choose_method(none, 0.02)
    assert best == "kpca_kmc" and why.startswith("no candidate names all four levels")


# x, y, vx, vy, ttc: two low-TTC clusters both within near_m and closing below
# fast_closing_mps (the absolute Alert guard fails for both), and two safe ones.
NEAR_PAIR = np.array(
    [
        [5.0, 1.0, -1.5, 0.0, 2.0],  # nearest, lowest TTC: Dangerous
        [11.0, -2.0, -2.0, 0.5, 4.5],  # low TTC, relatively farther and faster: Alert
        [6.0, 0.0, -0.5, 1.0, 9.5],
        [22.0, 6.0, -0.5, 1.0, 9.8],
    ]
)


def test_alert_relative_guard_reads_the_papers_words() -> None:
    result = name_clusters(NEAR_PAIR)
    assert result.ok
    assert result.names == ["Dangerous", "Alert", "Jointly Safe", "Independently Safe"]
    assert "relatively" in result.rule
    # the TTC guard stays absolute: a relatively far cluster with high TTC is not Alert
    calm = NEAR_PAIR.copy()
    calm[1, 4] = 8.0
    assert "Alert" in name_clusters(calm).missing


def test_alert_relative_guard_needs_a_farther_or_faster_cluster() -> None:
    # the would-be Alert is nearer and slower than Dangerous: no guard holds, Alert is missing
    names = ["Dangerous", "Alert", "Jointly Safe", "Independently Safe"]
    swapped = NEAR_PAIR[[1, 0, 2, 3]]
    assert check_names(swapped, names) == ["Alert"]
    assert check_names(NEAR_PAIR, names) == []
    # without a valid Dangerous cluster the relative guard has nothing to compare with
    assert "Alert" in check_names(NEAR_PAIR, ["Jointly Safe", "Alert", "Dangerous", "Alert"])


def test_pinned_tiered_discovery_keeps_the_kpca_sweep_and_the_definition() -> None:
    params = ClusteringParams(k_min=3, k_max=4, method="tiered", stability_resamples=2)
    found = discover_levels(_table(_states(6)), params, 0, naming=NamingParams())
    desc = found.describe()
    assert desc["method"] == "tiered"
    assert desc["method_reason"] == "pinned by risk.clustering.method"
    assert set(found.sweep.table.method) == {"kpca_kmc"}
    assert isinstance(found.clusterers["all"], TieredClusterer)
    assert isinstance(found.clusterers["ttc"], TieredClusterer)
    assert desc["naming"]["ok"]
    assert found.definition("synthetic")["method"] == "tiered"
    assert desc["stability"]["resamples"] == 2


def _safe_world(seed: int, ttc_high: np.ndarray | None = None) -> np.ndarray:
    """States whose high-TTC tier has two spatial blobs (x 3-10 m and 20-30 m), 25 % low TTC.

    ``ttc_high``: the TTC values the high tier draws from (default uniform 9-10 s).
    """
    rng = np.random.default_rng(seed)
    n, n_low = 800, 200
    high = rng.uniform(9, 10, n - n_low) if ttc_high is None else rng.choice(ttc_high, n - n_low)
    ttc = np.concatenate([rng.uniform(1, 4, n_low), high])
    x = np.where(rng.random(n) < 0.5, rng.uniform(3, 10, n), rng.uniform(20, 30, n))
    vx = -1.0 + rng.normal(0, 0.05, n)
    return np.column_stack([x, rng.uniform(-3, 3, n), vx, rng.normal(0, 0.3, n), ttc])


def _high_tier_split(est: TieredClusterer, x: np.ndarray, column: int) -> np.ndarray:
    """Mean of ``column`` over the members of each high-tier cluster."""
    high = x[:, 4] > est.threshold_
    labels = est.labels_[high]
    return np.array([x[high][labels == c, column].mean() for c in (2, 3)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tier_split_reads_the_whole_data_scale_not_the_leftover_ttc(seed: int) -> None:
    # the high tier's TTC is 9.4 or 10.0 s: a tiny spread on the whole data's TTC scale, but a
    # perfect two-point split once standardised within the tier; the tier's real structure is space
    x = _safe_world(seed, ttc_high=np.array([9.4, 10.0]))
    est = TieredClusterer(n_clusters=4, random_state=seed).fit(x)
    means_x = _high_tier_split(est, x, 0)
    assert abs(means_x[0] - means_x[1]) > 12  # near blob vs far blob
    high = x[:, 4] > est.threshold_
    for c in (2, 3):
        share_cap = np.mean(x[high][est.labels_[high] == c, 4] == 10.0)
        assert 0.3 < share_cap < 0.7  # both TTC values in each cluster: not a TTC split
    assert np.array_equal(est.predict(x), est.labels_)
