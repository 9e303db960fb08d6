"""Tracks → features: resampling, gaps, smoothing, v and TTC columns, the interaction rule."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prlp.config import FeatureParams, InteractionRule
from prlp.errors import InputError, SchemaError
from prlp.features import build_features, compute_features, time_to_collision
from prlp.features.interaction import interacting_tracks, path_entry_time
from prlp.features.pipeline import lowess_smooth, resample_times, split_at_gaps

NO_RULE = FeatureParams(interaction=InteractionRule(enabled=False))


def track(
    track_id: str,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    ego_speed: float = 5.0,
    yaw_rate: float | None = 0.0,
) -> pd.DataFrame:
    """A tracks table of one pedestrian sampled at times ``t`` (native frames 0, 1, ...)."""
    n = len(t)
    return pd.DataFrame(
        {
            "dataset": "test",
            "scene": "s0",
            "track_id": track_id,
            "frame": np.arange(n),
            "t": t,
            "x": x,
            "y": y,
            "ego_speed": np.full(n, ego_speed),
            "ego_yaw_rate": np.full(n, np.nan if yaw_rate is None else yaw_rate),
            "source": "unit",
        }
    )


def approaching(track_id: str = "a", seconds: float = 5.0, hz: float = 10.0) -> pd.DataFrame:
    """A pedestrian 20 m ahead, 1 m left, closing at 3 m/s (the car drives towards it)."""
    t = np.arange(0, seconds + 1e-9, 1 / hz)
    return track(track_id, t, 20.0 - 3.0 * t, np.full(len(t), 1.0))


def test_resampled_to_the_feature_rate_with_frame_index_and_time() -> None:
    out = compute_features(approaching(), NO_RULE)
    assert len(out) == int(5.0 * 6.5) + 1  # 33 frames in 5 s at 6.5 fps
    assert out["frame"].tolist() == list(range(len(out)))
    np.testing.assert_allclose(np.diff(out["t"]), 1 / 6.5)
    assert out["t"].iloc[0] == 0.0


def test_velocity_is_the_backward_difference_zero_on_the_first_frame() -> None:
    out = compute_features(approaching(), NO_RULE)
    assert out[["vx", "vy"]].iloc[0].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(out["vx"].iloc[1:], -3.0, atol=1e-6)  # linear stays linear
    np.testing.assert_allclose(out["vy"].iloc[1:], 0.0, atol=1e-6)


def test_ttc_column_follows_eq_4_and_the_cap() -> None:
    out = compute_features(approaching(), NO_RULE)
    assert out["ttc"].iloc[0] == 10.0  # v = 0 on the first frame: not closing
    expected = time_to_collision(out["x"], out["y"], out["vx"], out["vy"])
    np.testing.assert_allclose(out["ttc"], expected)
    last = out.iloc[-1]
    x_last = 20.0 - 3.0 * last["t"]  # closing at 3*x/|p| m/s over |p| m -> |p|^2 / (3x) s
    assert last["ttc"] == pytest.approx((x_last**2 + 1.0) / (3.0 * x_last), rel=1e-6)
    t = np.arange(0, 5, 0.1)
    far = compute_features(track("far", t, 45.0 - 3.0 * t, 0 * t), NO_RULE)
    assert (far["ttc"] == 10.0).all()  # 45 m at 3 m/s: 15 s down to 10.1 s, all capped
    assert (out["ttc"] <= 10.0).all()


def test_ego_columns_are_interpolated_and_a_missing_yaw_rate_stays_null() -> None:
    tracks = approaching()
    tracks["ego_speed"] = np.linspace(2.0, 4.0, len(tracks))
    out = compute_features(tracks, NO_RULE)
    np.testing.assert_allclose(out["ego_speed"], 2.0 + 2.0 * out["t"] / 5.0, atol=1e-9)
    t = np.arange(0, 3, 0.1)
    no_yaw = track("b", t, 10 - t, 0 * t, yaw_rate=None)
    assert compute_features(no_yaw, NO_RULE)["ego_yaw_rate"].isna().all()


def test_tracks_split_at_gaps_and_short_segments_are_dropped() -> None:
    t = np.r_[np.arange(0, 3, 0.1), np.arange(5, 8, 0.1), np.arange(10, 10.5, 0.1)]
    tracks = track("g", t, 20 - t, 0 * t + 1)
    out, summary = build_features(tracks, NO_RULE)
    assert sorted(out["track_id"].unique()) == ["g#0", "g#1"]  # the 0.5 s tail is too short
    assert summary.segments == 3 and summary.short_segments == 1
    assert out.groupby("track_id")["frame"].min().tolist() == [0, 0]
    assert out.loc[out["track_id"] == "g#1", "t"].iloc[0] == pytest.approx(5.0)


def test_split_and_grid_helpers() -> None:
    assert split_at_gaps(np.array([0.0, 0.5, 2.0, 2.4]), 1.0) == [slice(0, 2), slice(2, 4)]
    np.testing.assert_allclose(resample_times(1.0, 2.0, 2.0), [1.0, 1.5, 2.0])


def test_lowess_reduces_noise_and_keeps_a_line() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0, 10, 0.1)
    line = 3.0 - 1.2 * t
    np.testing.assert_allclose(lowess_smooth(t, line, 1.5, 0), line, atol=1e-9)
    noisy = line + rng.normal(0, 0.2, len(t))
    smoothed = lowess_smooth(t, noisy, 1.5, 0)
    assert np.std(smoothed - line) < 0.5 * np.std(noisy - line)


def test_path_entry_time_hand_cases() -> None:
    # In the path now; crossing from 6 m left at 1 m/s enters a 2 m half-width path at 4 s;
    # walking parallel 6 m left never enters; already passed (behind) never enters.
    x = np.array([5.0, 8.0, 8.0, -1.0])
    y = np.array([0.5, 6.0, 6.0, 0.0])
    vx = np.array([-5.0, 0.0, -5.0, -5.0])
    vy = np.array([0.0, -1.0, 0.0, 0.0])
    entry = path_entry_time(x, y, vx, vy, half_width_m=2.0, horizon_s=5.0)
    np.testing.assert_allclose(entry, [0.0, 4.0, np.inf, np.inf])
    assert np.isinf(path_entry_time(8.0, 6.0, 0.0, -1.0, 2.0, horizon_s=3.0))


def test_interaction_rule_drops_a_sidewalk_walker_and_keeps_crossings() -> None:
    t = np.arange(0, 4, 0.1)
    sidewalk = track("sidewalk", t, 25 - 8 * t, np.full(len(t), 6.0), ego_speed=8.0)
    crossing = track("crossing", t, 25 - 5 * t, 6.0 - 1.5 * t, ego_speed=5.0)
    stopped_car = track("stopped", t, np.full(len(t), 8.0), 5.0 - 1.4 * t, ego_speed=0.0)
    far = track("far", t, np.full(len(t), 40.0), 5.0 - 1.4 * t, ego_speed=0.0)
    tracks = pd.concat([sidewalk, crossing, stopped_car, far], ignore_index=True)
    out, summary = build_features(tracks, FeatureParams())
    assert sorted(out["track_id"].unique()) == ["crossing", "stopped"]
    assert summary.no_interaction == 2
    features = compute_features(tracks, NO_RULE)
    keep = interacting_tracks(features, InteractionRule(path_half_width_m=7.0))
    assert keep["sidewalk"] and not keep["far"]


def test_schema_errors_name_the_source() -> None:
    tracks = approaching().drop(columns=["y"])
    with pytest.raises(SchemaError, match=r"tracks\.parquet: missing column\(s\) y"):
        compute_features(tracks, NO_RULE, source="tracks.parquet")
    tracks = approaching()
    tracks.loc[3, "x"] = np.nan
    with pytest.raises(SchemaError, match=r"tracks\.parquet: column x has 1 missing"):
        compute_features(tracks, NO_RULE, source="tracks.parquet")


def test_nothing_left_is_an_input_error() -> None:
    with pytest.raises(InputError, match="no track has 10 frames"):
        compute_features(approaching(seconds=1.0), NO_RULE, source="short.parquet")


coord = st.floats(-30, 30, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(-10, 10), st.floats(-10, 10))
def test_path_entry_time_agrees_with_sampling(x: float, y: float, vx: float, vy: float) -> None:
    entry = float(path_entry_time(x, y, vx, vy, half_width_m=2.0, horizon_s=5.0))
    tau = np.linspace(0.0, 5.0, 2001)
    px, py = x + vx * tau, y + vy * tau
    inside = (px >= 0.0) & (np.abs(py) <= 2.0)
    if np.isfinite(entry):
        assert 0.0 <= entry <= 5.0
        assert x + vx * entry >= -1e-6 and abs(y + vy * entry) <= 2.0 + 1e-6
        if inside.any():  # the first sampled hit is no earlier than the exact entry
            assert tau[np.argmax(inside)] >= entry - 1e-9
    else:
        assert not inside.any()
