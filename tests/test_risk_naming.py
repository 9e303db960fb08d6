"""Level naming rule and Hungarian alignment (prlp.risk.naming)."""

from __future__ import annotations

import numpy as np
import pytest

from prlp.config import NamingParams
from prlp.risk.naming import align, check_names, name_clusters, name_levels

# x, y, vx, vy, ttc of the paper's four kinds of cluster (Campus descriptions, section 3.3.3)
PAPER = {
    "Dangerous": [6.0, 2.0, -4.0, -1.0, 1.5],  # close, closing, low TTC
    "Alert": [18.0, -3.0, -8.0, 0.5, 2.5],  # low TTC but farther, approaching faster
    "Jointly Safe": [5.0, 0.0, -0.3, 1.0, 9.5],  # close, not closing
    "Independently Safe": [22.0, 6.0, -0.5, 1.0, 9.0],  # far, high TTC
}


@pytest.mark.parametrize("seed", range(5))
def test_paper_clusters_get_paper_names_in_any_order(seed: int) -> None:
    order = np.random.default_rng(seed).permutation(4)
    names = list(PAPER)
    centroids = np.array([PAPER[names[i]] for i in order])
    assert name_levels(centroids) == [names[i] for i in order]


def test_rule_uses_ttc_first_then_range() -> None:
    # A far cluster with low TTC is risky (Alert), a near one with high TTC is Jointly Safe.
    c = np.array(
        [[30.0, 0, -20, 0, 1.5], [3.0, 0, 0, 0, 10], [2.0, 0, -1, 0, 2], [25.0, 0, 0, 0, 10]]
    )
    assert name_levels(c) == ["Alert", "Jointly Safe", "Dangerous", "Independently Safe"]


def test_other_k_names_extra_clusters_by_their_best_guarded_level() -> None:
    two = np.array([[20.0, 0, 0, 0, 10], [8.0, 0, -4, 0, 2]])
    result = name_clusters(two)
    assert result.names == ["Independently Safe", "Dangerous"]
    assert not result.ok and set(result.missing) == {"Alert", "Jointly Safe"}
    six = np.array(
        [
            [5.0, 0, -3, 0, 1.5],
            [15.5, 0, -6, 0, 2.5],
            [25.0, 0, -9, 0, 2.8],
            [4.0, 0, 0, 0, 10],
            [12.0, 0, 0, 0, 9.8],
            [30.0, 0, 0, 0, 9.9],
        ]
    )
    result = name_clusters(six)
    assert result.ok
    assert result.names[:3] == ["Dangerous", "Alert", "Alert"]
    assert result.names[3:] == ["Jointly Safe", "Jointly Safe", "Independently Safe"]


def test_a_harmless_cluster_is_never_named_dangerous() -> None:
    # issue 14: on KITTI the K//2 rule named a cluster at TTC 9.5 s Dangerous while the only
    # low-TTC cluster (4.3 s, 17.5 m away) was Alert. The guarded rule says Dangerous is missing.
    kitti = np.array(
        [
            [17.54, -0.6, -5.11, 0.58, 4.28],
            [13.52, 1.26, -0.91, -1.0, 9.86],
            [9.08, -3.34, -0.72, -0.95, 9.46],
            [19.5, 5.3, -1.18, -0.69, 9.93],
        ]
    )
    result = name_clusters(kitti)
    assert result.names[0] == "Alert"
    assert "Dangerous" not in result.names
    assert not result.ok and result.missing == ["Dangerous"]
    assert "TTC <= 6 s" in result.rule


def test_no_low_ttc_cluster_means_no_risky_level() -> None:
    calm = np.array(
        [
            [5.0, 1, -0.5, 0, 9.0],
            [8.0, -2, -0.4, 0, 9.5],
            [20.0, 4, 0.5, 1, 10],
            [25, -3, 1, -1, 10],
        ]
    )
    result = name_clusters(calm)
    assert result.missing == ["Dangerous", "Alert"]
    assert set(result.names) <= {"Jointly Safe", "Independently Safe"}


def test_thresholds_come_from_the_params() -> None:
    centroids = np.array(list(PAPER.values()))
    assert name_clusters(centroids).ok
    # with "close" meaning 4 m, nothing is close: Dangerous and Jointly Safe cannot be given
    strict = name_clusters(centroids, NamingParams(near_m=4.0))
    assert set(strict.missing) == {"Dangerous", "Jointly Safe"}
    # a cluster whose copied name no longer passes its guard does not make the level present
    assert check_names(centroids, list(PAPER), NamingParams(ttc_low_s=1.0, ttc_high_s=1.0)) == [
        "Dangerous",
        "Alert",
    ]


def test_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match="shape"):
        name_levels(np.zeros((4, 3)))


@pytest.mark.parametrize("seed", range(3))
def test_alignment_recovers_names_under_permuted_labels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    reference = np.array(list(PAPER.values()))
    # deliberately unusual reference names: alignment must copy them, not re-derive them
    ref_names = ["Alert", "Dangerous", "Independently Safe", "Jointly Safe"]
    perm = rng.permutation(4)
    moved = reference[perm] + rng.normal(0, 0.05, reference.shape)
    result = align(moved, reference, ref_names, scale=np.array([5.0, 5.0, 2.0, 2.0, 3.0]))
    assert result.names == [ref_names[p] for p in perm]
    assert result.mapping == {i: int(p) for i, p in enumerate(perm)}
    assert 0 < result.mean_shift < 0.1


def test_alignment_with_more_new_clusters_names_the_extra_by_rule() -> None:
    reference = np.array(list(PAPER.values()))
    extra = np.vstack([reference, [[40.0, 0, -20, 0, 2.0]]])
    result = align(extra, reference, list(PAPER))
    assert result.names[:4] == list(PAPER)
    assert 4 not in result.mapping
    assert result.names[4] in {"Dangerous", "Alert"}
