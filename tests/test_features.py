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
from prlp.features.causal import CAUSAL_COLUMNS, OnlineCausalFilter, causal_positions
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


def test_ego_columns_hold_the_newest_past_sample_and_a_missing_yaw_rate_stays_null() -> None:
    tracks = approaching()
    tracks["ego_speed"] = np.linspace(2.0, 4.0, len(tracks))
    out = compute_features(tracks, NO_RULE)
    raw_t, raw_v = tracks["t"].to_numpy(), tracks["ego_speed"].to_numpy()
    newest = np.searchsorted(raw_t, out["t"].to_numpy() + 1e-9, side="right") - 1
    np.testing.assert_allclose(out["ego_speed"], raw_v[newest])  # a model input: never ahead
    # changing the samples after a time changes no grid value before it
    later = tracks.assign(ego_speed=np.where(raw_t > 2.0, 50.0, raw_v))
    again = compute_features(later, NO_RULE)
    before = out["t"] <= 2.0
    assert before.sum() > 5
    np.testing.assert_array_equal(again["ego_speed"][before], out["ego_speed"][before])
    t = np.arange(0, 3, 0.1)
    no_yaw = track("b", t, 10 - t, 0 * t, yaw_rate=None)
    assert compute_features(no_yaw, NO_RULE)["ego_yaw_rate"].isna().all()
    # the summary counts the rows a model reading ego motion would take as 0
    with_yaw = track("a", t, 10 - t, 0 * t)
    _out, summary = build_features(pd.concat([with_yaw, no_yaw], ignore_index=True), NO_RULE)
    assert 0 < summary.rows_without_ego < summary.rows
    assert summary.rows_without_ego == int((_out["track_id"] == "b").sum())


def test_tracks_split_at_gaps_and_short_segments_are_dropped() -> None:
    t = np.r_[np.arange(0, 3, 0.1), np.arange(5, 8, 0.1), np.arange(10, 10.5, 0.1)]
    tracks = track("g", t, 20 - t, 0 * t + 1)
    out, summary = build_features(tracks, NO_RULE)
    assert sorted(out["track_id"].unique()) == ["g", "g#1"]  # the 0.5 s tail is too short
    assert summary.segments == 3 and summary.short_segments == 1
    # every grid row before the selection: the two kept segments and the dropped 0.5 s tail
    tail = len(resample_times(10.0, t[-1], NO_RULE.fps))
    assert summary.rows_before_selection == len(out) + tail and tail > 0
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
    everyone = compute_features(tracks, NO_RULE)
    assert summary.rows_before_selection == len(everyone) > summary.rows == len(out)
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


# --- runtime view: the causal (past-only) filter -------------------------------------------


def _noisy_walker(seed: int = 0, seconds: float = 8.0, hz: float = 10.0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds + 1e-9, 1 / hz)
    x = 20.0 - 3.0 * t + 0.2 * np.sin(t) + rng.normal(0, 0.1, len(t))
    y = 1.0 + 0.4 * t + rng.normal(0, 0.1, len(t))
    return track("w", t, x, y)


def test_features_carry_both_views() -> None:
    out = compute_features(_noisy_walker(), NO_RULE)
    for name in CAUSAL_COLUMNS:
        assert np.isfinite(out[name]).all()
    # the causal state follows eqs. 2-4 of the causal positions
    dt = 1 / 6.5
    np.testing.assert_allclose(out["vx_c"].iloc[1:], np.diff(out["x_c"]) / dt)
    assert out[["vx_c", "vy_c"]].iloc[0].tolist() == [0.0, 0.0]
    expected = time_to_collision(out["x_c"], out["y_c"], out["vx_c"], out["vy_c"])
    np.testing.assert_allclose(out["ttc_c"], expected)


def test_changing_future_raw_samples_leaves_causal_rows_unchanged() -> None:
    tracks = _noisy_walker(seed=2)
    cut = 4.0
    later = tracks["t"] > cut + 1e-9
    changed = tracks.copy()
    changed.loc[later, "x"] += 3.0 * np.sin(changed.loc[later, "t"])
    changed.loc[later, "y"] -= 2.0
    a = compute_features(tracks, NO_RULE)
    b = compute_features(changed, NO_RULE)
    past = a["t"] <= cut
    pd.testing.assert_frame_equal(
        a.loc[past, list(CAUSAL_COLUMNS)], b.loc[past, list(CAUSAL_COLUMNS)]
    )
    # ...whereas the whole-track LOWESS (the paper view) already sees the change before `cut`
    assert not np.allclose(a.loc[past, "x"], b.loc[past, "x"])


def test_causal_fit_keeps_a_line_and_reduces_noise() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(0, 10, 0.05)
    line = np.column_stack([3.0 - 1.2 * t, 0.5 * t])
    grid = np.arange(0, 10, 1 / 6.5)
    truth = np.column_stack([3.0 - 1.2 * grid, 0.5 * grid])
    # no lag on constant-velocity motion, even between samples (the fit extrapolates to g)
    np.testing.assert_allclose(causal_positions(t, line, grid, 1.0), truth, atol=1e-9)
    noisy = line + rng.normal(0, 0.2, line.shape)
    est = causal_positions(t, noisy, grid, 1.0)[10:]
    assert np.std(est - truth[10:]) < 0.6 * 0.2


def test_causal_fit_single_sample_and_errors() -> None:
    out = causal_positions(np.array([1.0]), np.array([[2.0, 3.0]]), np.array([1.0, 1.1]), 1.0)
    np.testing.assert_allclose(out, [[2.0, 3.0], [2.0, 3.0]])
    with pytest.raises(ValueError, match="before the first sample"):
        causal_positions(np.array([1.0, 2.0]), np.zeros((2, 2)), np.array([0.5]), 1.0)
    with pytest.raises(ValueError, match="window_s"):
        causal_positions(np.array([1.0]), np.zeros((1, 2)), np.array([1.0]), 0.0)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.01, 0.3), min_size=3, max_size=40),
    st.integers(0, 39),
    st.floats(0.2, 2.0),
    st.integers(0, 2**16),
)
def test_causal_positions_never_read_the_future(
    steps: list[float], cut: int, window: float, seed: int
) -> None:
    t = np.cumsum(np.r_[0.0, steps])
    cut = min(cut, len(t) - 1)
    rng = np.random.default_rng(seed)
    xy = rng.normal(0, 5, (len(t), 2))
    grid = np.linspace(t[0], t[-1], 25)
    other = xy.copy()
    other[cut + 1 :] += rng.normal(0, 50, other[cut + 1 :].shape)
    past = grid <= t[cut]
    a = causal_positions(t, xy, grid, window)[past]
    b = causal_positions(t, other, grid, window)[past]
    np.testing.assert_array_equal(a, b)


def test_online_filter_equals_the_batch_filter() -> None:
    rng = np.random.default_rng(7)
    peds = [f"p{i}" for i in range(12)]  # more than one growth of the slot array
    t = {p: np.cumsum(rng.uniform(0.03, 0.15, 60)) for p in peds}
    xy = {p: np.column_stack([20 - 3 * t[p], 1 + 0.5 * t[p]]) + rng.normal(0, 0.1, (60, 2))
          for p in peds}  # fmt: skip
    grid = np.arange(0.2, 5.0, 1 / 6.5)
    online = OnlineCausalFilter(1.0)
    fed = dict.fromkeys(peds, 0)
    online.update("gone", 0.0, 5.0, 5.0)
    online.forget("gone")  # its slot is reused, its samples never seen again
    for i, g in enumerate(grid):
        for p in peds:
            while fed[p] < 60 and t[p][fed[p]] <= g:
                online.update(p, t[p][fed[p]], *xy[p][fed[p]])
                fed[p] += 1
        got = online.estimate(peds, g)
        for j, p in enumerate(peds):
            want = causal_positions(t[p], xy[p], grid[i : i + 1], 1.0)[0]
            np.testing.assert_allclose(got[j], want, rtol=0, atol=1e-9)


def test_the_features_table_records_which_population_it_kept(tmp_path) -> None:
    """`prlp features` writes what its selection kept; the evaluation reads it back."""
    from typer.testing import CliRunner

    from prlp.cli import app
    from prlp.features.settings import population
    from prlp.io import read_parquet_metadata

    t = np.arange(0, 4, 0.1)
    sidewalk = track("sidewalk", t, 25 - 8 * t, np.full(len(t), 6.0), ego_speed=8.0)
    crossing = track("crossing", t, 25 - 5 * t, 6.0 - 1.5 * t, ego_speed=5.0)
    pd.concat([sidewalk, crossing], ignore_index=True).to_parquet(tmp_path / "tracks.parquet")
    out = tmp_path / "features.parquet"
    result = CliRunner().invoke(app, ["features", str(tmp_path / "tracks.parquet"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    found = population(read_parquet_metadata(out))
    assert found["rows"] == len(pd.read_parquet(out))
    assert found["no_interaction_tracks"] == 1 and found["short_segments"] == 0
    assert found["kept_share"] == pytest.approx(0.5, abs=0.05)  # one of two equal tracks
    assert "whole track" in str(found["rule"])
    assert population({})["kept_share"] is None  # a table that records nothing
    from prlp.features import FeatureSummary
    from prlp.features.settings import selection_metadata

    counts = FeatureSummary(rows=10, rows_before_selection=12, short_segments=1)
    off = population(selection_metadata(counts, interaction_rule=False))
    assert off["kept_share"] == pytest.approx(10 / 12) and "interaction rule is off" in off["rule"]
