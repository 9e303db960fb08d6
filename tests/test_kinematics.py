"""Feature maths of paper section 2.1 on hand-computed cases (eqs. 2–4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from prlp.features.kinematics import relative_velocity, time_to_collision


def test_relative_velocity_backward_difference_and_zero_first_frame() -> None:
    xy = np.array([[10.0, 2.0], [9.0, 2.5], [7.5, 2.5], [7.5, 2.5]])
    v = relative_velocity(xy, dt=0.5)
    expected = np.array([[0.0, 0.0], [-2.0, 1.0], [-3.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(v, expected)


def test_relative_velocity_keeps_batch_shape() -> None:
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(2, 3, 6, 2))
    v = relative_velocity(xy, dt=1 / 6.5)
    assert v.shape == xy.shape
    assert np.all(v[..., 0, :] == 0)
    np.testing.assert_allclose(v[1, 2, 4], (xy[1, 2, 4] - xy[1, 2, 3]) * 6.5)


@pytest.mark.parametrize("dt", [0.0, -0.1])
def test_relative_velocity_rejects_bad_dt(dt: float) -> None:
    with pytest.raises(ValueError, match="dt"):
        relative_velocity(np.zeros((3, 2)), dt)


def test_relative_velocity_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match="shape"):
        relative_velocity(np.zeros((3, 3)), 0.1)


def test_ttc_approaching_head_on() -> None:
    # 10 m ahead, closing at 2 m/s: 5 s.
    assert time_to_collision(10.0, 0.0, -2.0, 0.0) == pytest.approx(5.0)


def test_ttc_approaching_obliquely_uses_the_projection() -> None:
    # p = (6, 8), |p| = 10; v = (-3, 0): closing speed = -v.p/|p| = 18/10 = 1.8 m/s -> 10/1.8 s.
    assert time_to_collision(6.0, 8.0, -3.0, 0.0) == pytest.approx(10.0 / 1.8)


def test_ttc_receding_is_the_cap() -> None:
    assert time_to_collision(10.0, 0.0, 1.0, 0.0) == 10.0


def test_ttc_lateral_pass_abeam_is_the_cap() -> None:
    # Pedestrian beside the car (x = 0, y = 3) while the car drives on: v is perpendicular to p.
    assert time_to_collision(0.0, 3.0, -5.0, 0.0) == 10.0
    # Still ahead (x = 4): closing at 5*4/5 = 4 m/s over 5 m -> 1.25 s.
    assert time_to_collision(4.0, 3.0, -5.0, 0.0) == pytest.approx(1.25)


def test_ttc_standing_pedestrian_and_stationary_car_is_the_cap() -> None:
    assert time_to_collision(5.0, -1.0, 0.0, 0.0) == 10.0


def test_ttc_is_capped_at_ten_seconds_and_the_cap_is_a_parameter() -> None:
    # 30 m ahead closing at 2 m/s: 15 s, capped to 10 s (or to 20 s with cap_s=20 -> 15 s).
    assert time_to_collision(30.0, 0.0, -2.0, 0.0) == 10.0
    assert time_to_collision(30.0, 0.0, -2.0, 0.0, cap_s=20.0) == pytest.approx(15.0)


def test_ttc_at_the_origin_is_zero() -> None:
    assert time_to_collision(0.0, 0.0, 1.0, 0.0) == 0.0


def test_ttc_broadcasts() -> None:
    x = np.array([[10.0], [20.0], [40.0]])
    vx = np.array([-1.0, -2.0, -4.0, 1.0])
    ttc = time_to_collision(x, 0.0, vx, 0.0)
    assert ttc.shape == (3, 4)
    np.testing.assert_allclose(ttc[0], [10.0, 5.0, 2.5, 10.0])
    np.testing.assert_allclose(ttc[2], [10.0, 10.0, 10.0, 10.0])


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(finite, finite, finite, finite, st.floats(0, 2 * np.pi))
def test_ttc_is_bounded_and_rotation_invariant(
    x: float, y: float, vx: float, vy: float, angle: float
) -> None:
    ttc = float(time_to_collision(x, y, vx, vy))
    assert 0.0 <= ttc <= 10.0
    assume(np.hypot(x, y) > 1e-3)  # at the origin itself rounding decides
    c, s = np.cos(angle), np.sin(angle)
    rotated = float(
        time_to_collision(c * x - s * y, s * x + c * y, c * vx - s * vy, s * vx + c * vy)
    )
    assert rotated == pytest.approx(ttc, rel=1e-6, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=2, max_size=20), st.floats(0.01, 1.0))
def test_relative_velocity_integrates_back_to_positions(
    points: list[tuple[float, float]], dt: float
) -> None:
    xy = np.array(points)
    v = relative_velocity(xy, dt)
    np.testing.assert_allclose(xy[0] + np.cumsum(v * dt, axis=0), xy, atol=1e-9)


def test_past_rate_is_a_backward_difference_that_never_reads_ahead() -> None:
    from prlp.timeseries import past_rate

    t = np.array([0.0, 0.1, 0.3, 0.4])
    v = np.array([1.0, 2.0, 2.0, 5.0])
    np.testing.assert_allclose(past_rate(v, t), [10.0, 10.0, 0.0, 30.0])
    changed = v.copy()
    changed[3] = -7.0  # only the last sample
    np.testing.assert_array_equal(past_rate(changed, t)[:3], past_rate(v, t)[:3])
