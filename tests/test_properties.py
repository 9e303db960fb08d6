"""Property-based tests (hypothesis) of the feature maths and the table schema validation.

Feature maths (paper section 2.1, :mod:`prlp.features.kinematics`): TTC bounds and limits, TTC
invariance to rotating the scene about the ego vehicle and to a change of units, the TTC of a
head-on approach, the velocity of a constant-velocity track (raw differences and through the
whole feature stage). Schema (:func:`prlp.schema.validate`): valid tracks/features tables pass
unchanged in meaning; every kind of damage gives a :class:`~prlp.errors.SchemaError` that names
the source and the column, never another exception.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from prlp.config import FeatureParams
from prlp.errors import SchemaError
from prlp.features import compute_features
from prlp.features.kinematics import relative_velocity, time_to_collision
from prlp.schema import FEATURES, TRACKS, validate

coord = st.floats(-80, 80, allow_nan=False, allow_infinity=False)
speed = st.floats(-30, 30, allow_nan=False, allow_infinity=False)
cap = st.floats(0.1, 60, allow_nan=False)
angle = st.floats(0, 2 * math.pi, allow_nan=False)
arrays = st.integers(1, 50).flatmap(
    lambda n: st.tuples(
        *[st.lists(coord if i < 2 else speed, min_size=n, max_size=n) for i in range(4)]
    )
)
FAST = settings(max_examples=100, deadline=None)
TABLES = settings(max_examples=40, deadline=None)


@FAST
@given(arrays, cap)
def test_ttc_is_within_zero_and_the_cap_and_finite(cols, cap_s):
    x, y, vx, vy = (np.asarray(c) for c in cols)
    ttc = time_to_collision(x, y, vx, vy, cap_s)
    assert ttc.shape == x.shape
    assert np.isfinite(ttc).all()
    assert (ttc >= 0).all() and (ttc <= cap_s).all()
    approach = -(vx * x + vy * y)
    # not closing → exactly the cap (unless the pedestrian is at the origin)
    away = (approach <= 0) & (np.hypot(x, y) > 0)
    assert (ttc[away] == cap_s).all()


@FAST
@given(coord, coord, speed, speed, angle, cap)
def test_ttc_is_invariant_to_rotating_the_scene_about_the_ego_vehicle(x, y, vx, vy, theta, cap_s):
    c, s = math.cos(theta), math.sin(theta)
    rot = time_to_collision(c * x - s * y, s * x + c * y, c * vx - s * vy, s * vx + c * vy, cap_s)
    ref = time_to_collision(x, y, vx, vy, cap_s)
    approach = -(vx * x + vy * y)
    # at the not-closing/closing boundary rounding may flip the branch: stay away from it
    assume(abs(approach) > 1e-6 * (1 + math.hypot(x, y) * math.hypot(vx, vy)))
    assert rot == pytest.approx(ref, rel=1e-9, abs=1e-9)


@FAST
@given(coord, coord, speed, speed, st.floats(0.01, 100), cap)
def test_ttc_does_not_depend_on_the_unit_of_length(x, y, vx, vy, k, cap_s):
    """Scaling positions and velocities alike (metres → feet) leaves times unchanged."""
    approach = -(vx * x + vy * y)
    assume(abs(approach) > 1e-6 * (1 + math.hypot(x, y) * math.hypot(vx, vy)))
    scaled = time_to_collision(k * x, k * y, k * vx, k * vy, cap_s)
    assert scaled == pytest.approx(time_to_collision(x, y, vx, vy, cap_s), rel=1e-9, abs=1e-9)


@FAST
@given(st.floats(0.5, 80), st.floats(0.1, 30), angle, cap)
def test_ttc_of_a_head_on_approach_is_distance_over_speed(dist, v, theta, cap_s):
    c, s = math.cos(theta), math.sin(theta)
    ttc = time_to_collision(dist * c, dist * s, -v * c, -v * s, cap_s)
    assert ttc == pytest.approx(min(dist / v, cap_s), rel=1e-9)


@FAST
@given(coord, coord, speed, speed, st.floats(1.01, 10), cap)
def test_faster_closing_never_raises_the_ttc(x, y, vx, vy, k, cap_s):
    assert (
        time_to_collision(x, y, k * vx, k * vy, cap_s)
        <= time_to_collision(x, y, vx, vy, cap_s) + 1e-9
    )


@FAST
@given(
    coord,
    coord,
    speed,
    speed,
    st.integers(2, 60),
    st.sampled_from([1 / 6.5, 0.1, 0.04, 1.0]),
)
def test_velocity_of_a_constant_velocity_track_is_that_velocity(x0, y0, vx, vy, n, dt):
    t = np.arange(n) * dt
    xy = np.column_stack([x0 + vx * t, y0 + vy * t])
    v = relative_velocity(xy, dt)
    assert (v[0] == 0).all()  # eqs. 2-3: zero on the first frame
    np.testing.assert_allclose(v[1:, 0], vx, atol=1e-9 * (1 + abs(x0) + abs(vx) * n * dt) / dt)
    np.testing.assert_allclose(v[1:, 1], vy, atol=1e-9 * (1 + abs(y0) + abs(vy) * n * dt) / dt)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(5, 25),
    st.floats(-6, 6),
    st.floats(-2.5, 0.5),
    st.floats(-1.5, 1.5),
    st.sampled_from([10.0, 15.0, 25.0]),
    st.floats(2.0, 4.0),
)
def test_feature_stage_recovers_the_velocity_of_a_constant_velocity_track(x0, y0, vx, vy, hz, dur):
    """Through LOWESS smoothing and resampling, a straight track keeps its exact velocity."""
    t = np.arange(int(dur * hz) + 1) / hz
    tracks = pd.DataFrame(
        {
            "dataset": "prop",
            "scene": "s",
            "track_id": "p1",
            "frame": np.arange(len(t)),
            "t": t,
            "x": x0 + vx * t,
            "y": y0 + vy * t,
            "ego_speed": 0.0,
            "ego_yaw_rate": 0.0,
            "source": "truth",
        }
    )
    params = FeatureParams(min_track_frames=3, interaction={"enabled": False})
    out = compute_features(tracks, params, source="constant-velocity track")
    assert len(out) >= 3
    np.testing.assert_allclose(out["vx"].iloc[1:], vx, atol=1e-6)
    np.testing.assert_allclose(out["vy"].iloc[1:], vy, atol=1e-6)
    assert out["vx"].iloc[0] == 0 and out["vy"].iloc[0] == 0
    np.testing.assert_allclose(np.diff(out["t"]), 1 / params.fps, atol=1e-9)
    expected = time_to_collision(out["x"], out["y"], out["vx"], out["vy"], params.ttc_cap_s)
    np.testing.assert_allclose(out["ttc"], expected)


# ----------------------------------------------------------------------------- schema


@st.composite
def tracks_tables(draw, features: bool = False):
    n_tracks = draw(st.integers(1, 4))
    rows = []
    for k in range(n_tracks):
        n = draw(st.integers(1, 6))
        for f in range(n):
            row = {
                "dataset": "ds",
                "scene": draw(st.sampled_from(["a", "b/c", "../d", "é"])),
                "track_id": f"t{k}",
                "frame": f,
                "t": f / 6.5,
                "x": draw(coord),
                "y": draw(coord),
                "ego_speed": draw(st.none() | speed),
                "ego_yaw_rate": draw(st.none() | st.floats(-1, 1)),
                "source": "lidar",
            }
            if features:
                row |= {"vx": draw(speed), "vy": draw(speed), "ttc": draw(st.floats(0, 10))}
                row |= {f"{c}_c": row[c] for c in ("x", "y", "vx", "vy", "ttc")}  # runtime view
            rows.append(row)
    return pd.DataFrame(rows)


@TABLES
@given(tracks_tables(), st.booleans())
def test_valid_tracks_pass_with_schema_types_and_values_kept(df, shuffle_columns):
    if shuffle_columns:
        df = df[list(reversed(df.columns))].assign(extra=1)
    out = validate(df, "tracks", "t.parquet")
    assert list(out.columns[: len(TRACKS.names)]) == TRACKS.names
    assert str(out["frame"].dtype) == "int64" and str(out["x"].dtype) == "float64"
    np.testing.assert_array_equal(out["x"].to_numpy(), df["x"].to_numpy())
    assert list(out["track_id"]) == list(df["track_id"])
    if shuffle_columns:
        assert "extra" in out.columns
    # validating twice is the identity
    pd.testing.assert_frame_equal(validate(out, "tracks", "t.parquet"), out)


@TABLES
@given(tracks_tables(features=True))
def test_valid_features_pass(df):
    out = validate(df, "features", "f.parquet")
    assert list(out.columns) == FEATURES.names


DAMAGES = ("nan", "inf", "null_id", "drop_column", "duplicate_key", "fractional_frame", "text_x")


@settings(max_examples=80, deadline=None)
@given(tracks_tables(features=True), st.sampled_from(DAMAGES), st.data())
def test_damaged_tables_give_a_schema_error_naming_source_and_column(df, damage, data):
    kind = data.draw(st.sampled_from(["tracks", "features"]))
    row = data.draw(st.integers(0, len(df) - 1))
    column = data.draw(
        st.sampled_from(["x", "y", "t"] + (["vx", "vy", "ttc"] if kind == "features" else []))
    )
    df = df.copy()
    if damage == "nan":
        df.loc[row, column] = np.nan
    elif damage == "inf":
        df.loc[row, column] = -np.inf
    elif damage == "null_id":
        column = "track_id"
        df["track_id"] = df["track_id"].astype(object)
        df.loc[row, column] = None
    elif damage == "drop_column":
        df = df.drop(columns=[column])
    elif damage == "duplicate_key":
        df = pd.concat([df, df.iloc[[row]]], ignore_index=True)
        column = "track_id"
    elif damage == "fractional_frame":
        column = "frame"
        df["frame"] = df["frame"].astype(float)
        df.loc[row, "frame"] = df.loc[row, "frame"] + 0.5
    elif damage == "text_x":
        column = "x"
        df["x"] = df["x"].astype(object)
        df.loc[row, "x"] = "twelve"
    with pytest.raises(SchemaError) as info:
        validate(df, kind, "bad.parquet")
    message = str(info.value)
    assert message.startswith("bad.parquet: ")
    assert column in message or "duplicate key" in message


@FAST
@given(st.sampled_from(["tracks", "features", "risk"]))
def test_empty_tables_are_refused(kind):
    with pytest.raises(SchemaError, match=r"bad.parquet: .*empty"):
        validate(pd.DataFrame(), kind, "bad.parquet")
