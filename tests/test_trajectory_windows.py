"""Windows (over the shared history builder), grouped folds and the constant-velocity baseline.

numpy only, no torch.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from trajectory_fixtures import FPS, synthetic_features

from prlp.protocol import grouped_folds
from prlp.trajectory import ConstantVelocityPredictor, build_windows, input_columns


def _track(n: int, track_id: str = "a", t0: float = 0.0, scene: str = "s") -> pd.DataFrame:
    t = t0 + np.arange(n) / FPS
    x = np.arange(n, dtype=float)
    return pd.DataFrame(
        {"scene": scene, "track_id": track_id, "frame": np.arange(n), "t": t, "x": x, "y": 0.0}
    ).assign(x_c=x + 100.0, y_c=-1.0)  # distinct causal columns: which view fills the inputs


def test_window_count_shapes_and_content() -> None:
    w = build_windows(_track(12), ("x", "y"), t_pred=3, min_obs=4, max_obs=6, view="paper")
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


def test_runtime_view_reads_causal_inputs_but_whole_track_truth() -> None:
    w = build_windows(_track(12), ("x", "y"), t_pred=3, min_obs=4, max_obs=6)
    assert w.history[0, :, 0].tolist() == [100, 100, 100, 101, 102, 103]
    assert (w.history[..., 1] == -1.0).all()
    assert w.future[0, :, 0].tolist() == [4, 5, 6]  # truth: the whole-track columns


def test_short_tracks_give_no_window_and_gaps_split_tracks() -> None:
    table = pd.concat([_track(5, "short"), _track(10, "gap"), _track(10, "gap", t0=10.0)])
    w = build_windows(table, ("x", "y"), t_pred=2, min_obs=4, max_obs=8, group_by="track")
    assert set(w.groups) == {"gap"}  # 5 frames < 4 observed + 2 predicted
    assert len(w) == 2 * (10 - 2 - 4 + 1)  # no window crosses the gap
    assert (np.diff(w.future[:, :, 0], axis=1) == 1).all()


def test_groups_scene_by_default_track_on_request() -> None:
    table = pd.concat(
        [_track(10, "ped1#1"), _track(10, "ped1#2", t0=10.0), _track(10, "ped2", scene="z")]
    )
    by_track = build_windows(table, ("x", "y"), 2, 4, 8, group_by="track")
    assert sorted(set(by_track.groups)) == ["ped1", "ped2"]
    by_scene = build_windows(table, ("x", "y"), 2, 4, 8)
    assert sorted(set(by_scene.groups)) == ["|s", "|z"]


def test_groups_agree_across_horizons() -> None:
    f = synthetic_features(n_tracks=23, seed=1)
    short = build_windows(f, ("x", "y"), 1, 4, 10)
    long = build_windows(f, ("x", "y"), 8, 4, 10)
    assert set(long.groups) <= set(short.groups)


def test_folds_over_windows_are_grouped_complete_and_seeded() -> None:
    f = synthetic_features(n_tracks=23, seed=1)
    w = build_windows(f, ("x", "y"), t_pred=5, min_obs=4, max_obs=10, group_by="track")
    splits = list(grouped_folds(w.groups, folds=5, repeats=2, seed=3))
    assert len(splits) == 10
    for rep in (0, 1):
        tests = [s.test for s in splits if s.repeat == rep]
        assert np.array_equal(np.sort(np.concatenate(tests)), np.arange(len(w)))  # a partition
    for s in splits:
        assert not set(w.groups[s.train]) & set(w.groups[s.test])  # no test track in training
        assert len(s.test) > 0.1 * len(w)  # balanced


def test_constant_velocity_is_exact_on_a_straight_constant_speed_track() -> None:
    t = np.arange(20) / FPS
    x, y = 25.0 - 4.2 * t, -3.0 + 1.1 * t
    table = pd.DataFrame({"scene": "s", "track_id": "a", "t": t, "x": x, "y": y})
    w = build_windows(table, ("x", "y"), t_pred=8, min_obs=4, max_obs=12, view="paper")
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
