"""Windows, grouped folds and the constant-velocity baseline (numpy only, no torch)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from trajectory_fixtures import FPS, synthetic_features

from prlp.errors import InputError
from prlp.trajectory import (
    ConstantVelocityPredictor,
    group_folds,
    input_columns,
    make_windows,
    track_arrays,
)


def _track(n: int, track_id: str = "a", t0: float = 0.0) -> pd.DataFrame:
    t = t0 + np.arange(n) / FPS
    return pd.DataFrame({"track_id": track_id, "t": t, "x": np.arange(n, dtype=float), "y": 0.0})


def test_window_count_shapes_and_content() -> None:
    groups, arrays = track_arrays(_track(12), ("x", "y"))
    w = make_windows(groups, arrays, t_pred=3, min_obs=4, max_obs=6)
    # t from the 4th frame (index 3) to the last leaving 3 frames (index 8): 6 windows
    assert len(w) == 6
    assert w.history.shape == (6, 6, 2) and w.future.shape == (6, 3, 2)
    assert w.lengths.tolist() == [4, 5, 6, 6, 6, 6]
    # first window: observed x = 0..3 right-aligned, padding repeats the oldest row
    assert w.history[0, :, 0].tolist() == [0, 0, 0, 1, 2, 3]
    assert w.future[0, :, 0].tolist() == [4, 5, 6]
    # last window observes x = 3..8 and predicts 9..11 (the track's last frame)
    assert w.history[-1, :, 0].tolist() == [3, 4, 5, 6, 7, 8]
    assert w.future[-1, :, 0].tolist() == [9, 10, 11]
    assert [h.shape[0] for h in w.histories()] == [4, 5, 6, 6, 6, 6]


def test_short_tracks_give_no_window_and_gaps_split_tracks() -> None:
    table = pd.concat([_track(5, "short"), _track(10, "gap"), _track(10, "gap", t0=10.0)])
    groups, arrays = track_arrays(table, ("x", "y"))
    assert groups == ["gap", "gap", "short"]
    assert [len(a) for a in arrays] == [10, 10, 5]
    w = make_windows(groups, arrays, t_pred=2, min_obs=4, max_obs=8)
    assert set(w.groups) == {"gap"}  # 5 frames < 4 observed + 2 predicted
    assert len(w) == 2 * (10 - 2 - 4 + 1)


def test_split_suffix_keeps_pieces_of_one_pedestrian_in_one_group() -> None:
    table = pd.concat([_track(10, "ped1#1"), _track(10, "ped1#2", t0=10.0), _track(10, "ped2")])
    groups, _ = track_arrays(table, ("x", "y"))
    assert groups == ["ped1", "ped1", "ped2"]


def test_folds_are_grouped_complete_and_seeded() -> None:
    f = synthetic_features(n_tracks=23, seed=1)
    groups, arrays = track_arrays(f, ("x", "y"))
    w = make_windows(groups, arrays, t_pred=5, min_obs=4, max_obs=10)
    splits = list(group_folds(w.groups, folds=5, repeats=2, seed=3))
    assert len(splits) == 10
    for rep in (0, 1):
        tests = [test for r, _, _, test in splits if r == rep]
        assert np.array_equal(np.sort(np.concatenate(tests)), np.arange(len(w)))  # a partition
    for _, _, train, test in splits:
        assert not set(w.groups[train]) & set(w.groups[test])  # no test track in training
        assert len(test) > 0.1 * len(w)  # balanced
    again = list(group_folds(w.groups, folds=5, repeats=2, seed=3))
    assert all(np.array_equal(a[3], b[3]) for a, b in zip(splits, again, strict=True))
    first = {tuple(sorted(set(w.groups[s[3]]))) for s in splits[:5]}
    second = {tuple(sorted(set(w.groups[s[3]]))) for s in splits[5:]}
    assert first != second  # repeats reshuffle the tracks


def test_too_few_tracks_for_the_folds() -> None:
    with pytest.raises(InputError, match="need >= 5 folds"):
        list(group_folds(np.array(["a", "b", "a"], dtype=object), 5, 1, 0))


def test_constant_velocity_is_exact_on_a_straight_constant_speed_track() -> None:
    t = np.arange(20) / FPS
    x, y = 25.0 - 4.2 * t, -3.0 + 1.1 * t
    table = pd.DataFrame({"track_id": "a", "t": t, "x": x, "y": y})
    groups, arrays = track_arrays(table, ("x", "y"))
    w = make_windows(groups, arrays, t_pred=8, min_obs=4, max_obs=12)
    cv = ConstantVelocityPredictor(t_pred=8, fps=FPS)
    pred = cv.predict(w.histories())
    assert pred.shape == (len(w), 8, 2)
    np.testing.assert_allclose(pred, w.future, atol=1e-9)


def test_constant_velocity_interface_and_bad_history() -> None:
    cv = ConstantVelocityPredictor(t_pred=3, fps=6.5, input_columns=input_columns(True))
    assert cv.input_columns == ("x", "y", "ego_speed", "ego_yaw_rate")
    out = cv.predict([np.array([[0.0, 0.0, 5.0, 0.0], [1.0, 2.0, 5.0, 0.0]])])
    np.testing.assert_allclose(out[0], [[2, 4], [3, 6], [4, 8]])
    assert cv.predict([]).shape == (0, 3, 2)
    with pytest.raises(ValueError, match="need"):
        cv.predict([np.zeros((1, 4))])


def test_importing_the_package_and_baseline_does_not_import_torch() -> None:
    code = (
        "import sys, prlp.cli, prlp.trajectory; "
        "from prlp.trajectory import ConstantVelocityPredictor; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_clip_groups_join_the_views_of_one_recording() -> None:
    parts = []
    for scene, tid in (
        ("dut/c1/veh1", "a"),
        ("dut/c1/veh2", "b"),
        ("dut/c2/veh1", "c"),
        ("0007", "d"),
    ):
        part = _track(10, tid)
        part["scene"] = scene
        parts.append(part)
    table = pd.concat(parts)
    groups, _ = track_arrays(table, ("x", "y"), group_by="clip")
    assert groups == ["dut/c1", "dut/c1", "dut/c2", "0007"]
