"""The simulated world: ego motion, pedestrians and static clutter, as sampled arrays.

A :class:`World` holds everything on a fine time grid (100 Hz) in a planar world frame
(x east, y north, metres): the ego pose of ``base_link`` (rear-axle midpoint), each pedestrian's
position and presence, and static obstacles (poles as cylinders, parked cars and buildings as
boxes). It is built either from a built-in scenario (:func:`scenario_world`) or by replaying a
tracks table (:func:`tracks_world`): the ego pose is integrated from ``ego_speed`` and
``ego_yaw_rate`` and each pedestrian's vehicle-frame position is placed in the world with it.

Built-in scenarios (an urban T-junction; the ego drives in the right lane along +x):

* ``crossing``: pedestrians cross the road ahead and clear the ego's path 0.8–2.5 s before it
  arrives; a bystander walks along the sidewalk.
* ``yielding``: the ego brakes to a stop before the crosswalk, pedestrians cross, the ego leaves.
* ``walking_along``: pedestrians walk along both sidewalks in both directions.

These three are scripted (nobody reacts to anybody). The interactive scenes ``urban`` (a
four-way intersection) and ``campus`` (a shared campus road), where pedestrians and the ego
vehicle react to each other, are built by :func:`prlp.sim.fleet.scene_world`; ``scenario_world``
dispatches to it for those names.

Each has the maneuver ``straight`` or ``right_turn`` (a 9 m radius right turn into the side
road, whose crosswalk the pedestrians then use); ``mixed`` draws scenario and maneuver from the
seed. Everything random comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from prlp.errors import InputError

DT = 0.01  # world time step (s)
SCENARIOS = ("crossing", "yielding", "walking_along", "mixed")
INTERACTIVE = ("urban", "campus")  # interactive scenes of prlp.sim.fleet (agents that react)
MANEUVERS = ("straight", "right_turn")
LANE_Y = -1.75  # ego lane centre (m)
TURN_RADIUS = 9.0  # right-turn radius (m)
FRONT_OVERHANG = 3.7  # rear axle to front bumper (m)


def check_request(
    kind: tuple[str, str, Sequence[str]],
    maneuver: str | None,
    maneuvers: Sequence[str],
    duration_s: float,
    *,
    duration_of: str,
) -> None:
    """Refuse an unknown scene kind or maneuver, or a non-positive duration (:class:`InputError`).

    ``kind`` is ``(what, name, allowed names)``, e.g. ``("scenario", "crossing", SCENARIOS)``;
    ``duration_of`` names what lasts ``duration_s`` (``drive``, ``scene``) in the message.
    """
    what, name, names = kind
    if name not in names:
        raise InputError(f"unknown {what} {name!r}; expected one of {', '.join(names)}")
    if maneuver is not None and maneuver not in maneuvers:
        raise InputError(f"unknown maneuver {maneuver!r}; expected one of {', '.join(maneuvers)}")
    if duration_s <= 0:
        raise InputError(f"{duration_of} duration must be positive (got {duration_s})")


@dataclass
class Box:
    """An oriented box standing on the ground (parked car, building)."""

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    kind: str = "car"


@dataclass
class Pole:
    """A vertical cylinder standing on the ground (pole, tree trunk)."""

    x: float
    y: float
    radius: float
    height: float


@dataclass
class World:
    """Sampled ego and pedestrian motion plus static obstacles.

    Attributes:
        t: Time grid (s), step :data:`DT`, starting at 0.
        ego: ``(T, 5)`` ego ``x, y, yaw, speed, yaw_rate`` of ``base_link``.
        peds: ``(T, P, 2)`` pedestrian world positions (NaN where absent).
        heights: ``(P,)`` pedestrian heights (m).
        radii: ``(P,)`` pedestrian body radii (m).
        ped_ids: ``(P,)`` pedestrian names.
        poles: Static cylinders.
        boxes: Static boxes.
        name: Scenario name (or the replayed scene).
    """

    t: np.ndarray
    ego: np.ndarray
    peds: np.ndarray
    heights: np.ndarray
    radii: np.ndarray
    ped_ids: list[str]
    poles: list[Pole] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    name: str = "scenario"

    def at(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Ego state ``(5,)`` and pedestrian positions ``(P, 2)`` at ``time`` (nearest sample)."""
        i = int(np.clip(round(time / DT), 0, len(self.t) - 1))
        return self.ego[i], self.peds[i]


# ------------------------------------------------------------------------------- ego motion
def _path(maneuver: str, x_turn: float, length: float = 600.0) -> np.ndarray:
    """Sampled ego path ``(S, 4)``: arc length, x, y, yaw at 5 cm spacing."""
    ds = 0.05
    if maneuver == "straight":
        s = np.arange(0, length, ds)
        return np.column_stack([s, s, np.full_like(s, LANE_Y), np.zeros_like(s)])
    r = TURN_RADIUS
    s1 = np.arange(0, x_turn, ds)
    seg1 = np.column_stack([s1, np.full_like(s1, LANE_Y), np.zeros_like(s1)])
    theta = np.arange(0, np.pi / 2, ds / r)
    cx, cy = x_turn, LANE_Y - r
    seg2 = np.column_stack([cx + r * np.sin(theta), cy + r * np.cos(theta), -theta])
    s3 = np.arange(0, length, ds)
    seg3 = np.column_stack([np.full_like(s3, cx + r), cy - s3, np.full_like(s3, -np.pi / 2)])
    xyz = np.vstack([seg1, seg2, seg3])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xyz[:, :2], axis=0).T))])
    return np.column_stack([s, xyz])


def _ego_from_profile(path: np.ndarray, t: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Ego states along ``path`` for a speed profile sampled on ``t``."""
    s = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(t))])
    x = np.interp(s, path[:, 0], path[:, 1])
    y = np.interp(s, path[:, 0], path[:, 2])
    yaw = np.interp(s, path[:, 0], np.unwrap(path[:, 3]))
    yaw_rate = np.gradient(yaw, t)
    return np.column_stack([x, y, yaw, speed, yaw_rate])


def _cumulative_s(t: np.ndarray, speed: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(t))])


# ------------------------------------------------------------------------------ pedestrians
def _walk(t: np.ndarray, keyframes: list[tuple[float, float, float]]) -> np.ndarray:
    """Positions ``(T, 2)`` along piecewise-linear keyframes ``(time, x, y)`` (held at the ends)."""
    kt = np.array([k[0] for k in keyframes])
    return np.column_stack(
        [np.interp(t, kt, [k[1] for k in keyframes]), np.interp(t, kt, [k[2] for k in keyframes])]
    )


def _crosswalk(maneuver: str, x_turn: float) -> tuple[np.ndarray, np.ndarray]:
    """The two curb ends (A, B) of the crosswalk on the ego's way (A on the left of travel)."""
    if maneuver == "straight":
        xc = x_turn + TURN_RADIUS + LANE_Y - 6.0  # a crosswalk before the junction
        return np.array([xc, 6.5]), np.array([xc, -6.5])
    xr = x_turn + TURN_RADIUS - LANE_Y  # side-road centre line x
    yc = LANE_Y - TURN_RADIUS - 4.0
    return np.array([xr + 6.5, yc]), np.array([xr - 6.5, yc])


def scenario_world(
    scenario: str, seed: int, duration_s: float, maneuver: str | None = None
) -> World:
    """Build a built-in scenario.

    Args:
        scenario: ``crossing``, ``yielding``, ``walking_along`` or ``mixed``.
        seed: Random seed (everything random is drawn from it).
        duration_s: Length of the drive (s); events are placed inside it.
        maneuver: ``straight`` or ``right_turn``; None = straight (``mixed``: from the seed).

    Returns:
        The world.

    Raises:
        InputError: Unknown scenario or maneuver, or a non-positive duration.
    """
    if scenario in INTERACTIVE:
        from prlp.sim.fleet import scene_world

        return scene_world(scenario, seed, duration_s, maneuver)
    check_request(
        ("scenario", scenario, SCENARIOS), maneuver, MANEUVERS, duration_s, duration_of="drive"
    )
    rng = np.random.default_rng(seed)
    if scenario == "mixed":
        scenario = str(rng.choice(SCENARIOS[:3]))
        maneuver = maneuver or str(rng.choice(MANEUVERS))
    maneuver = maneuver or "straight"
    t = np.arange(0.0, duration_s + 1.0 + DT / 2, DT)
    v0 = rng.uniform(5.0, 8.0)
    event_t = duration_s * rng.uniform(0.55, 0.7)  # when the ego reaches the crosswalk
    turn_speed = 4.0 if maneuver == "right_turn" else v0
    # Place the junction so that the ego reaches the crosswalk at event_t.
    speed = np.full_like(t, v0)
    if maneuver == "right_turn":
        slow_start = max(event_t - 3.0, 0.2)
        speed = np.interp(
            t, [0, slow_start, slow_start + 1.5, t[-1]], [v0, v0, turn_speed, turn_speed]
        )
    s_of_t = _cumulative_s(t, speed)
    s_event = float(np.interp(event_t, t, s_of_t))
    # distance along the path from the start to the crosswalk, as a function of x_turn
    probe = _path(maneuver, 100.0)
    a, b = _crosswalk(maneuver, 100.0)
    mid = (a + b) / 2
    s_cw_probe = probe[np.argmin(np.hypot(probe[:, 1] - mid[0], probe[:, 2] - mid[1])), 0]
    x_turn = 100.0 + (s_event + FRONT_OVERHANG) - s_cw_probe
    x_turn = max(x_turn, 6.0)
    path = _path(maneuver, x_turn)
    a, b = _crosswalk(maneuver, x_turn)
    mid = (a + b) / 2
    near = np.argmin(np.hypot(path[:, 1] - mid[0], path[:, 2] - mid[1]))
    s_cw = float(path[near, 0])
    c_on_path = path[near, 1:3]  # where the ego path crosses the crosswalk
    along = np.array([np.cos(path[near, 3]), np.sin(path[near, 3])])  # road direction there

    peds: list[np.ndarray] = []
    if scenario == "yielding":
        s_stop = max(s_cw - FRONT_OVERHANG - 2.5, 1.0)
        v_slow = turn_speed
        d_brake = min(v_slow**2 / (2 * 2.0), 0.8 * s_stop)
        decel = v_slow**2 / (2 * d_brake)
        t_brake = float(np.interp(s_stop - d_brake, s_of_t, t))
        t_stopped = t_brake + v_slow / decel
        walk_speeds = rng.uniform(1.1, 1.6, size=rng.integers(1, 3))
        starts = t_stopped + rng.uniform(-0.5, 1.0) + np.arange(len(walk_speeds)) * 1.2
        dist_ac = np.linalg.norm(c_on_path - a)
        t_go = (
            max(st + (dist_ac + 2.0) / ws for st, ws in zip(starts, walk_speeds, strict=True)) + 0.5
        )
        speed = np.where(t < t_brake, speed, np.maximum(v_slow - decel * (t - t_brake), 0.0))
        speed = np.where(t > t_go, np.minimum(1.5 * (t - t_go), v0), speed)
        for st, ws in zip(starts, walk_speeds, strict=True):
            t_end = st + np.linalg.norm(b - a) / ws
            onward = b + 8.0 * along * rng.choice([-1.0, 1.0])
            peds.append(_walk(t, [(st, *a), (t_end, *b), (t_end + 8.0 / ws, *onward)]))
    elif scenario == "crossing":
        for k in range(int(rng.integers(1, 4))):
            ws = rng.uniform(1.1, 1.7)
            start, end = (a, b) if k % 2 == 0 else (b, a)
            dist = np.linalg.norm(c_on_path - start)
            margin = rng.uniform(0.8, 2.5) + 1.5 * k
            t_arrive = float(np.interp(s_cw - FRONT_OVERHANG, s_of_t, t))
            t_start = t_arrive - margin - (dist + 2.0) / ws
            t_end = t_start + np.linalg.norm(end - start) / ws
            peds.append(_walk(t, [(t_start, *start), (t_end, *end)]))
    if scenario in ("crossing", "walking_along"):
        n_walkers = 1 if scenario == "crossing" else int(rng.integers(2, 5))
        for _ in range(n_walkers):
            # a right-turning ego crosses the right sidewalk at the side road: walkers keep left
            side = 1.0 if maneuver == "right_turn" else rng.choice([-1.0, 1.0])
            ws = rng.uniform(1.0, 1.6) * rng.choice([-1.0, 1.0])
            x0 = rng.uniform(0.15, 0.9) * (s_event + 25.0)
            y0 = side * rng.uniform(6.5, 8.0)
            peds.append(_walk(t, [(0.0, x0, y0), (t[-1], x0 + ws * t[-1], y0)]))
    ego = _ego_from_profile(path, t, speed)
    heights = rng.uniform(1.6, 1.9, size=len(peds))
    radii = rng.uniform(0.22, 0.28, size=len(peds))
    world = World(
        t=t,
        ego=ego,
        peds=np.stack(peds, axis=1) if peds else np.zeros((len(t), 0, 2)),
        heights=heights,
        radii=radii,
        ped_ids=[f"ped{i}" for i in range(len(peds))],
        name=f"{scenario}_{maneuver}",
    )
    world.boxes.extend(_buildings(x_turn, maneuver))
    add_clutter(world, rng)
    return world


def _buildings(x_turn: float, maneuver: str) -> list[Box]:
    """Building blocks around a T-junction whose side road leaves to the right (−y)."""
    xr = x_turn + TURN_RADIUS - LANE_Y
    west, east = xr - 10.0, xr + 10.0
    x0, x1 = -60.0, xr + 200.0
    blocks = [
        Box((x0 + x1) / 2, 17.5, 0.0, x1 - x0, 15.0, 12.0, "building"),
        Box((x0 + west) / 2, -80.0, 0.0, west - x0, 140.0, 10.0, "building"),
        Box((east + x1) / 2, -80.0, 0.0, x1 - east, 140.0, 10.0, "building"),
    ]
    return blocks


def add_clutter(world: World, rng: np.random.Generator, spacing: float = 18.0) -> None:
    """Poles and parked cars along the ego path, kept clear of the ego, pedestrians, buildings.

    Poles stand 7.0–7.8 m left / 4.0–4.8 m right of the ego lane centre (the sidewalk edges),
    parked cars 5.75 m left / 2.75 m right (the parking lanes), about every ``spacing`` metres.
    """
    ego_xy = world.ego[::10, :2]
    yaws = world.ego[::10, 2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ego_xy, axis=0).T))])
    ped_xy = world.peds[::10].reshape(-1, 2)
    ped_xy = ped_xy[np.isfinite(ped_xy).all(axis=1)]

    def clear(x: float, y: float, radius: float) -> bool:
        if np.hypot(ego_xy[:, 0] - x, ego_xy[:, 1] - y).min() < radius + 1.6:
            return False
        if len(ped_xy) and np.hypot(ped_xy[:, 0] - x, ped_xy[:, 1] - y).min() < radius + 0.8:
            return False
        for b in world.boxes:
            dx, dy = x - b.x, y - b.y
            c, sn = np.cos(b.yaw), np.sin(b.yaw)
            if abs(c * dx + sn * dy) < b.length / 2 + radius and abs(-sn * dx + c * dy) < (
                b.width / 2 + radius
            ):
                return False
        return True

    for s0 in np.arange(-20.0, s[-1] + 80.0, spacing):
        i = int(np.clip(np.searchsorted(s, s0), 0, len(s) - 1))
        beyond = s0 - s[i]  # extrapolate straight before the start and after the end
        yaw = yaws[i]
        ux, uy = np.cos(yaw), np.sin(yaw)
        nx, ny = -uy, ux  # left normal
        bx, by = ego_xy[i, 0] + beyond * ux, ego_xy[i, 1] + beyond * uy
        for pole_lat, car_lat in ((rng.uniform(7.0, 7.8), 5.75), (-rng.uniform(4.0, 4.8), -2.75)):
            along = rng.uniform(-3.0, 3.0)
            px, py = bx + pole_lat * nx + along * ux, by + pole_lat * ny + along * uy
            if clear(px, py, 0.2):
                world.poles.append(Pole(px, py, rng.uniform(0.08, 0.15), rng.uniform(3.0, 6.0)))
            if rng.uniform() < 0.5:
                along = rng.uniform(0.3, 0.7) * spacing
                cx, cy = bx + car_lat * nx + along * ux, by + car_lat * ny + along * uy
                if clear(cx, cy, 2.5):
                    world.boxes.append(
                        Box(
                            cx,
                            cy,
                            yaw,
                            rng.uniform(4.0, 4.8),
                            rng.uniform(1.7, 1.9),
                            rng.uniform(1.4, 1.6),
                            "car",
                        )
                    )


# --------------------------------------------------------------------------- tracks replay
def tracks_world(
    tracks: pd.DataFrame,
    seed: int,
    scene: str | None = None,
    duration_s: float | None = None,
    max_gap_s: float = 1.0,
) -> World:
    """Replay one scene of a tracks table (TRACKS schema) as a world.

    The ego pose is integrated from the per-frame ``ego_speed`` and ``ego_yaw_rate``
    (missing values count as 0); each pedestrian's vehicle-frame ``x, y`` is then placed in the
    world with the ego pose of its frame and interpolated in time. A pedestrian is present from
    its first to its last observation, except across gaps longer than ``max_gap_s``.

    Args:
        tracks: A tracks table.
        seed: Random seed (pedestrian sizes, clutter).
        scene: Scene to replay (default: the first in sort order).
        duration_s: Cut the replay to this length (s).
        max_gap_s: Longest observation gap bridged by interpolation (s).

    Raises:
        InputError: Empty table, unknown scene, or a scene too short to replay.
    """
    if tracks.empty:
        raise InputError("tracks table is empty: nothing to replay")
    scenes = sorted(tracks["scene"].astype(str).unique())
    scene = scene if scene is not None else scenes[0]
    df = tracks[tracks["scene"].astype(str) == scene].sort_values(["t", "track_id"])
    if df.empty:
        raise InputError(f"scene {scene!r} is not in the tracks table ({len(scenes)} scenes)")
    rng = np.random.default_rng(seed)
    per_frame = df.groupby("t", sort=True)[["ego_speed", "ego_yaw_rate"]].first().fillna(0.0)
    ft = per_frame.index.to_numpy(float) - float(df["t"].min())
    if len(ft) < 2:
        raise InputError(f"scene {scene!r} has fewer than 2 frames: cannot replay it")
    end = ft[-1] if duration_s is None else min(ft[-1], duration_s)
    t = np.arange(0.0, end + DT / 2, DT)
    v = np.interp(t, ft, per_frame["ego_speed"].to_numpy(float))
    w = np.interp(t, ft, per_frame["ego_yaw_rate"].to_numpy(float))
    yaw = np.concatenate([[0.0], np.cumsum((w[1:] + w[:-1]) / 2 * DT)])
    x = np.concatenate(
        [[0.0], np.cumsum((v[1:] * np.cos(yaw[1:]) + v[:-1] * np.cos(yaw[:-1])) / 2 * DT)]
    )
    y = np.concatenate(
        [[0.0], np.cumsum((v[1:] * np.sin(yaw[1:]) + v[:-1] * np.sin(yaw[:-1])) / 2 * DT)]
    )
    ego = np.column_stack([x, y, yaw, v, w])
    ids = sorted(df["track_id"].astype(str).unique())
    peds = np.full((len(t), len(ids), 2), np.nan)
    t_min = float(df["t"].min())
    for j, tid in enumerate(ids):
        g = df[df["track_id"].astype(str) == tid]
        gt = g["t"].to_numpy(float) - t_min
        idx = np.clip(np.round(gt / DT).astype(int), 0, len(t) - 1)
        ex, ey, eyaw = ego[idx, 0], ego[idx, 1], ego[idx, 2]
        px, py = g["x"].to_numpy(float), g["y"].to_numpy(float)
        wx = ex + px * np.cos(eyaw) - py * np.sin(eyaw)
        wy = ey + px * np.sin(eyaw) + py * np.cos(eyaw)
        present = (t >= gt[0] - DT / 2) & (t <= gt[-1] + DT / 2)
        if len(gt) > 1:
            pos = np.searchsorted(gt, t).clip(1, len(gt) - 1)
            gap = gt[pos] - gt[pos - 1]
            present &= gap <= max_gap_s
        peds[present, j, 0] = np.interp(t[present], gt, wx)
        peds[present, j, 1] = np.interp(t[present], gt, wy)
    world = World(
        t=t,
        ego=ego,
        peds=peds,
        heights=rng.uniform(1.6, 1.9, size=len(ids)),
        radii=rng.uniform(0.22, 0.28, size=len(ids)),
        ped_ids=ids,
        name=str(scene),
    )
    add_clutter(world, rng)
    return world
