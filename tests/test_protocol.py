"""The evaluation protocol: scene groups, grouped repeated folds, fold summaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.errors import InputError, SchemaError
from prlp.protocol import Fold, fold_summary, grouped_folds, pedestrian_id, scene_groups


def _rows(pairs: list[tuple[str, str, str]]) -> pd.DataFrame:
    """Two rows per (dataset, scene, track_id)."""
    return pd.DataFrame(
        [{"dataset": d, "scene": s, "track_id": t, "frame": f} for d, s, t in pairs for f in (0, 1)]
    )


def test_pedestrian_id_strips_vehicle_and_split_suffix() -> None:
    assert pedestrian_id("vci-dut:clip_1:v3:p7#1") == "vci-dut:clip_1:p7"
    assert pedestrian_id("vci-dut:clip_1:v12:p7") == "vci-dut:clip_1:p7"
    assert pedestrian_id("kitti:0001:4#0") == "kitti:0001:4"
    assert pedestrian_id("drive:3") == "drive:3"


def test_kitti_groups_are_sequences() -> None:
    table = _rows(
        [("kitti", "0001", "kitti:0001:1"), ("kitti", "0001", "kitti:0001:2"),
         ("kitti", "0002", "kitti:0002:1")]
    )  # fmt: skip
    groups = scene_groups(table)
    assert len(groups) == len(table)
    assert groups[0] == groups[2] != groups[4]
    assert len(set(groups)) == 2


def test_vci_ego_scenes_sharing_a_pedestrian_are_merged() -> None:
    table = _rows(
        [
            ("vci-dut", "c1/veh1", "vci-dut:c1:v1:p5"),
            ("vci-dut", "c1/veh2", "vci-dut:c1:v2:p5"),  # p5 seen by veh1 and veh2 → merged
            ("vci-dut", "c1/veh2", "vci-dut:c1:v2:p6"),
            ("vci-dut", "c1/veh3", "vci-dut:c1:v3:p6"),  # p6 links veh3 through veh2
            ("vci-dut", "c1/veh4", "vci-dut:c1:v4:p9"),  # shares nobody → own group
            ("vci-dut", "c2/veh1", "vci-dut:c2:v1:p5"),  # another clip's p5 is another person
        ]
    )
    g = pd.Series(scene_groups(table), index=table["scene"]).groupby(level=0).first()
    assert g["c1/veh1"] == g["c1/veh2"] == g["c1/veh3"]
    assert g["c1/veh4"] != g["c1/veh1"]
    assert g["c2/veh1"] not in {g["c1/veh1"], g["c1/veh4"]}
    assert g["c1/veh1"] == "vci-dut|c1/veh1"  # labelled by the smallest merged scene


def test_same_scene_name_in_two_datasets_stays_apart() -> None:
    table = _rows([("a", "s", "a:s:1"), ("b", "s", "b:s:1")])
    groups = scene_groups(table)
    assert groups[0] != groups[2]


def test_group_by_track_drops_split_suffix() -> None:
    table = _rows([("kitti", "0001", "kitti:0001:1#0"), ("kitti", "0001", "kitti:0001:1#1"),
                   ("kitti", "0001", "kitti:0001:2")])  # fmt: skip
    groups = scene_groups(table, "track")
    assert groups[0] == groups[2] == "kitti:0001:1"
    assert groups[4] == "kitti:0001:2"


def test_scene_groups_errors() -> None:
    with pytest.raises(InputError, match="group_by"):
        scene_groups(_rows([("a", "s", "t")]), "clip")
    with pytest.raises(SchemaError, match="scene"):
        scene_groups(pd.DataFrame({"track_id": ["t"]}))


def _groups(n_groups: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 30, size=n_groups)
    return np.repeat([f"g{i}" for i in range(n_groups)], sizes).astype(object)


def test_grouped_folds_partition_rows_and_never_split_a_group() -> None:
    groups = _groups(23)
    splits = list(grouped_folds(groups, folds=5, repeats=3, seed=7))
    assert [(f.repeat, f.fold) for f in splits] == [(r, k) for r in range(3) for k in range(5)]
    for rep in range(3):
        tests = [f.test for f in splits if f.repeat == rep]
        assert np.array_equal(np.sort(np.concatenate(tests)), np.arange(len(groups)))
    for f in splits:
        assert isinstance(f, Fold)
        assert not set(groups[f.train]) & set(groups[f.test])
        assert len(f.train) + len(f.test) == len(groups)
    # repeats reshuffle: the fold of some group changes between repeats
    first = {g: f.fold for f in splits if f.repeat == 0 for g in set(groups[f.test])}
    second = {g: f.fold for f in splits if f.repeat == 1 for g in set(groups[f.test])}
    assert first != second


def test_grouped_folds_are_seeded_and_balanced() -> None:
    groups = _groups(40, seed=3)
    a = list(grouped_folds(groups, 5, 2, seed=1))
    b = list(grouped_folds(groups, 5, 2, seed=1))
    c = list(grouped_folds(groups, 5, 2, seed=2))
    assert all(np.array_equal(x.test, y.test) for x, y in zip(a, b, strict=True))
    assert any(not np.array_equal(x.test, y.test) for x, y in zip(a, c, strict=True))
    sizes = [len(f.test) for f in a if f.repeat == 0]
    assert max(sizes) - min(sizes) < 30  # greedy balance: within one group's size


def test_grouped_folds_need_enough_groups() -> None:
    with pytest.raises(InputError, match="only 2 group"):
        list(grouped_folds(np.array(["a", "b", "a"], dtype=object), 5, 1, 0))
    with pytest.raises(InputError):
        list(grouped_folds(np.array(["a", "b"], dtype=object), 1, 1, 0))


def test_fold_summary() -> None:
    s = fold_summary([1.0, 2.0, 3.0, float("nan"), None])
    assert s["mean"] == pytest.approx(2.0)
    assert s["std"] == pytest.approx(1.0)
    assert (s["min"], s["max"]) == (1.0, 3.0)
    assert s["values"] == [1.0, 2.0, 3.0, None, None]
    assert fold_summary([4.0])["std"] == 0.0
    assert fold_summary([])["mean"] is None


@pytest.mark.shared_data
def test_real_scene_groups_never_split_a_pedestrian(shared_data: Path) -> None:
    """KITTI: one group per sequence. VCI-DUT: no pedestrian of a clip in two groups."""
    from conftest import shared_subdir

    from prlp.config import ImportParams
    from prlp.datasets.kitti import load_kitti
    from prlp.datasets.vci import load_vci

    kitti = load_kitti(shared_subdir(shared_data, "kitti-tracking"), ImportParams())
    groups = scene_groups(kitti)
    assert len(set(groups)) == kitti["scene"].nunique()
    dut = load_vci(shared_subdir(shared_data, "vci-dut"), ImportParams(), "vci-dut")
    groups = pd.Series(scene_groups(dut))
    peds = dut["track_id"].map(pedestrian_id).reset_index(drop=True)
    assert groups.groupby(peds).nunique().max() == 1
    clips = dut["scene"].str.rsplit("/", n=1).str[0].reset_index(drop=True)
    assert dut["scene"].nunique() > len(set(groups)) >= clips.nunique()  # egos merged, not clips
