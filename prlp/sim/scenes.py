"""Scene layouts and their populations: an urban intersection and a campus road.

Both put the ego vehicle on a road along +x (right lane, ``y = −1.75`` m) and draw the
pedestrians' plans (:class:`prlp.sim.agents.PedPlan`) around its route, timed so that most of
them meet it:

* ``urban``: a four-way intersection at ``x_j`` (road half-width 3.5 m, sidewalks to 7 m) with a
  crosswalk on each arm; the ego goes straight, turns right or left (and may stop at the stop
  line first). Pedestrians walk the sidewalks, reach a crosswalk kerb, wait for a gap, cross and
  turn along the far sidewalk; a few jaywalk mid-block; some walk in groups of 2–3.
* ``campus``: a shared campus road (half-width 3 m), a slow ego (2.5–4.5 m/s) that yields
  often; pedestrians cross anywhere at an angle, walk along the road edge (towards or away from
  the vehicle), step around it, in groups.

Timing: the ego's nominal arrival at each conflict point is known from its desired speed; each
crossing pedestrian reaches its kerb a random offset before or after it (−6…+3 s), so that some
cross well ahead, some wait, some are yielded to and some hurry.
"""

from __future__ import annotations

import numpy as np

from prlp.sim.agents import EgoPlan, PedPlan

LANE_Y = -1.75
KINDS = ("urban", "campus")
MANEUVERS = ("straight", "right_turn", "left_turn")
_DS = 0.1  # path sample spacing (m)


def route(maneuver: str, x_j: float, length: float = 400.0) -> np.ndarray:
    """The ego path ``(S, 4)`` (arc length, x, y, yaw) through an intersection at ``x_j``."""
    if maneuver == "straight":
        x = np.arange(0.0, length, _DS)
        xy = np.column_stack([x, np.full_like(x, LANE_Y)])
    else:
        right = maneuver == "right_turn"
        r = 8.0 if right else 11.0
        x_lane = x_j - 1.75 if right else x_j + 1.75  # lane of the cross road
        x_start = x_lane - r
        sign = -1.0 if right else 1.0
        cy = LANE_Y + sign * r
        x1 = np.arange(0.0, x_start, _DS)
        seg1 = np.column_stack([x1, np.full_like(x1, LANE_Y)])
        theta = np.arange(0.0, np.pi / 2, _DS / r)
        seg2 = np.column_stack([x_start + r * np.sin(theta), cy - sign * r * np.cos(theta)])
        y3 = np.arange(0.0, length - x_start, _DS)
        seg3 = np.column_stack([np.full_like(y3, x_lane), cy + sign * y3])
        xy = np.vstack([seg1, seg2, seg3])
    d = np.diff(xy, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    yaw = np.concatenate([yaw, yaw[-1:]])
    return np.column_stack([s, xy, yaw])


def conflict(path: np.ndarray, a: np.ndarray, b: np.ndarray) -> float | None:
    """Arc length where the segment ``a → b`` crosses the path, or None."""
    xy = path[:, 1:3]
    d = b - a
    n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
    side = (xy - a) @ n
    change = np.flatnonzero(np.sign(side[:-1]) != np.sign(side[1:]))
    for k in change:
        p = xy[k]
        u = float((p - a) @ d / (d @ d))
        if -0.05 <= u <= 1.05:
            return float(path[k, 0])
    return None


def _arrival(path: np.ndarray, s: float, v: float) -> float:
    return max(s - 3.7, 0.0) / v


def _crossers(
    rng: np.random.Generator,
    path: np.ndarray,
    kerb_a: np.ndarray,
    kerb_b: np.ndarray,
    approach: np.ndarray,
    onward: np.ndarray,
    v_nominal: float,
    gid: list[int],
    gap: tuple[float, float],
) -> list[PedPlan]:
    """A pedestrian (or a group) that walks ``approach → kerb_a``, crosses, goes ``onward``."""
    cs = conflict(path, kerb_a, kerb_b)
    speed = float(np.clip(rng.normal(1.5, 0.2), 0.8, 2.1))
    walk_in = float(np.hypot(*(kerb_a - approach)))
    eta = _arrival(path, cs, v_nominal) if cs is not None else rng.uniform(5, 25)
    t_kerb = eta + rng.uniform(-6.0, 3.0)
    t_start = max(t_kerb - walk_in / speed, 0.0)
    size = int(rng.choice([1, 1, 1, 2, 2, 3]))
    group = None
    if size > 1:
        group = gid[0]
        gid[0] += 1
    across = (kerb_b - kerb_a) / max(float(np.hypot(*(kerb_b - kerb_a))), 1e-9)
    side = np.array([-across[1], across[0]])
    plans = []
    gap_s = float(rng.uniform(*gap))
    hurry = float(rng.uniform(1.25, 1.7))
    for m in range(size):
        off = side * 0.7 * (m - (size - 1) / 2) + across * rng.normal(0, 0.15)
        wps = np.array([approach, kerb_a, kerb_b, onward]) + off
        plans.append(
            PedPlan(
                waypoints=wps,
                t_start=t_start + rng.uniform(0, 0.4),
                speed=speed * rng.uniform(0.95, 1.05),
                cross=1,
                conflict_s=cs,
                gap_s=gap_s,
                hurry=hurry,
                group=group,
                leader=m == 0,
            )
        )
    return plans


def _walker(rng: np.random.Generator, y: float, x0: float, length: float, t0: float) -> PedPlan:
    """Walking along at lateral position ``y`` from ``x0`` for ``length`` metres (either way)."""
    sign = rng.choice([-1.0, 1.0])
    speed = float(np.clip(rng.normal(1.5, 0.2), 0.8, 2.1))
    mid = x0 + sign * length / 2
    jog = rng.uniform(-0.8, 0.8)  # a gentle turn half-way
    wps = np.array([[x0, y], [mid, y + jog], [x0 + sign * length, y + jog]])
    return PedPlan(waypoints=wps, t_start=t0, speed=speed)


def urban(
    rng: np.random.Generator, duration_s: float, maneuver: str | None = None
) -> tuple[EgoPlan, list[PedPlan], dict[str, float]]:
    """An urban four-way intersection (see the module docstring)."""
    maneuver = maneuver or str(rng.choice(MANEUVERS, p=[0.7, 0.15, 0.15]))
    v_des = float(rng.uniform(5.0, 8.0))
    x_j = v_des * duration_s * rng.uniform(0.25, 0.45) + 12.0
    path = route(maneuver, x_j)
    stops = [x_j - 10.0] if rng.random() < 0.35 else []
    ego = EgoPlan(
        path=path, v_des=v_des, courtesy=float(rng.uniform(0.5, 0.9)), stop_s=stops,
        stop_wait_s=float(rng.uniform(1.0, 3.0)), a_max=0.6, b_comf=1.2,
    )  # fmt: skip
    gid = [0]
    plans: list[PedPlan] = []
    gap = (2.0, 4.0)
    arms = {  # kerb pairs of the four crosswalks, ordered (near kerb, far kerb)
        "near": (np.array([x_j - 9.0, 4.5]), np.array([x_j - 9.0, -4.5])),
        "far": (np.array([x_j + 9.0, -4.5]), np.array([x_j + 9.0, 4.5])),
        "right": (np.array([x_j - 4.5, -9.0]), np.array([x_j + 4.5, -9.0])),
        "left": (np.array([x_j + 4.5, 9.0]), np.array([x_j - 4.5, 9.0])),
    }
    on_route = {"straight": ["near", "far"], "right_turn": ["near", "right"]}
    relevant = on_route.get(maneuver, ["near", "left"])
    centre = np.array([x_j, 0.0])
    for _ in range(int(rng.integers(5, 9))):
        pool = relevant if rng.random() < 0.85 else list(arms)
        name = str(rng.choice(pool))
        a, b = arms[name]
        if rng.random() < 0.5:
            a, b = b, a
        axis = 0 if name in ("near", "far") else 1  # the sidewalk runs along x (or y)
        out_a, out_b = np.zeros(2), np.zeros(2)
        out_a[axis] = np.sign((a - centre)[axis])
        out_b[axis] = np.sign((b - centre)[axis])
        approach = a + out_a * rng.uniform(6.0, 18.0)
        onward = b + out_b * rng.uniform(8.0, 20.0)
        plans += _crossers(rng, path, a, b, approach, onward, v_des, gid, gap)
    for _ in range(int(rng.integers(1, 3))):  # jaywalkers mid-block, before the junction
        xm = rng.uniform(0.3, 0.85) * (x_j - 15.0) + 10.0
        a = np.array([xm, 5.0]) if rng.random() < 0.5 else np.array([xm, -5.0])
        b = np.array([xm + rng.uniform(-3, 3), -a[1]])
        approach = a + np.array([rng.uniform(-8, 8), np.sign(a[1]) * 0.5])
        onward = b + np.array([rng.uniform(-10, 10), np.sign(b[1]) * 0.5])
        plans += _crossers(rng, path, a, b, approach, onward, v_des, gid, (3.5, 6.5))
    for _ in range(int(rng.integers(2, 5))):  # sidewalk walkers
        y = rng.choice([-1.0, 1.0]) * rng.uniform(4.5, 6.5)
        x0, length = rng.uniform(0, x_j + 20), rng.uniform(20, 50)
        plans.append(_walker(rng, y, x0, length, rng.uniform(0, duration_s * 0.6)))
    return ego, plans, {"x_j": x_j}


def campus(
    rng: np.random.Generator, duration_s: float, maneuver: str | None = None
) -> tuple[EgoPlan, list[PedPlan], dict[str, float]]:
    """A shared campus road with a slow, courteous ego vehicle (see the module docstring)."""
    maneuver = maneuver or str(rng.choice(MANEUVERS, p=[0.8, 0.1, 0.1]))
    v_des = float(rng.uniform(2.5, 4.5))
    x_j = v_des * duration_s * rng.uniform(0.4, 0.6) + 8.0
    path = route(maneuver, x_j)
    ego = EgoPlan(
        path=path, v_des=v_des, courtesy=float(rng.uniform(0.6, 0.95)), a_max=0.5, b_comf=1.0
    )
    gid = [0]
    plans: list[PedPlan] = []
    reach = v_des * duration_s
    for _ in range(int(rng.integers(5, 10))):  # crossing anywhere, at an angle
        s_c = rng.uniform(6.0, max(reach * 0.9, 10.0))
        k = int(np.clip(np.searchsorted(path[:, 0], s_c), 0, len(path) - 1))
        c, yaw = path[k, 1:3], path[k, 3]
        n = np.array([-np.sin(yaw), np.cos(yaw)])
        u = np.array([np.cos(yaw), np.sin(yaw)])
        side = rng.choice([-1.0, 1.0])
        slant = rng.uniform(-0.5, 0.5)
        a = c + side * 4.0 * n - slant * 2.0 * u
        b = c - side * 4.0 * n + slant * 2.0 * u
        approach = a + side * n * rng.uniform(2.0, 8.0) + u * rng.uniform(-6, 6)
        onward = b - side * n * rng.uniform(2.0, 8.0) + u * rng.uniform(-8, 8)
        plans += _crossers(rng, path, a, b, approach, onward, v_des, gid, (1.5, 3.5))
    for _ in range(int(rng.integers(2, 5))):  # walking along the road edge
        y = rng.choice([-1.0, 1.0]) * rng.uniform(3.8, 5.0)
        x0, length = rng.uniform(0, reach + 10), rng.uniform(15, 40)
        plans.append(_walker(rng, y, x0, length, rng.uniform(0, duration_s * 0.6)))
    return ego, plans, {"x_j": x_j}


BUILDERS = {"urban": urban, "campus": campus}
