"""Interacting pedestrians and an ego vehicle, stepped jointly at 10 Hz.

A small intent-and-interaction model (documented here, no external dependency):

**Pedestrians** follow a plan (:class:`PedPlan`): waypoints in the world frame, a preferred
speed, and optionally one *crossing* leg (waypoint ``cross`` → ``cross + 1``) that cuts the ego
vehicle's path at arc length ``conflict_s``. Their motion is a social-force model: relaxation
towards the desired velocity (``tau_s``) plus exponential repulsion from nearby pedestrians,
with bounded acceleration. Their intent is a small state machine:

* ``walk`` along the waypoints (turning at each one);
* impatience: the accepted gap shrinks the longer a pedestrian has waited;
* at the kerb of the crossing leg, ``wait`` unless the gap is accepted: the ego vehicle's time of
  arrival at the conflict point exceeds the pedestrian's critical gap (``gap_s``), or the ego is
  (nearly) stopped, or it has passed;
* ``cross``: if the ego would arrive before the pedestrian clears its lane, a pedestrian still
  near the kerb steps back and waits (yields); one already on the road hurries
  (``hurry`` × preferred speed: accelerating to beat the vehicle);
* group members (same ``group``) wait and go with their leader.

**The ego vehicle** follows a sampled path with an intelligent-driver-model speed control: a
desired speed limited on curves (lateral acceleration ``a_lat``), and stop points in front of
obstacles: pedestrians in (or about to enter) its corridor, pedestrians waiting at a kerb it
decides to yield to (a per-encounter draw with probability ``courtesy``), and optional stop
lines (stop, wait ``stop_wait_s``, go).

:func:`simulate` returns positions on the 10 Hz grid; everything random comes from the
``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STEP = 0.1  # simulation step (s)
FRONT = 3.7  # rear axle → front bumper (m)
REAR = 1.0  # rear axle → rear bumper (m)
CORRIDOR = 1.6  # half-width of the ego's swept corridor (m)


@dataclass
class EgoPlan:
    """The ego vehicle's route and driving style.

    Attributes:
        path: ``(S, 4)`` arc length, x, y, yaw of ``base_link`` at a fine spacing.
        v_des: Desired speed on straight road (m/s).
        courtesy: Probability of yielding to a pedestrian waiting at a kerb ahead.
        a_lat: Largest comfortable lateral acceleration (m/s²), limiting the curve speed.
        a_max: IDM acceleration (m/s²).
        b_comf: IDM comfortable deceleration (m/s²).
        headway_s: IDM time headway (s).
        stop_s: Arc lengths of stop lines (the front bumper stops there, then goes).
        stop_wait_s: Standstill at a stop line (s).
        v0: Initial speed (m/s).
    """

    path: np.ndarray
    v_des: float
    courtesy: float = 0.5
    a_lat: float = 2.0
    a_max: float = 1.0
    b_comf: float = 1.5
    headway_s: float = 1.0
    stop_s: list[float] = field(default_factory=list)
    stop_wait_s: float = 1.5
    v0: float | None = None


@dataclass
class PedPlan:
    """One pedestrian's intent.

    Attributes:
        waypoints: ``(W, 2)`` world points, the first is the start.
        t_start: When the pedestrian appears (s).
        speed: Preferred walking speed (m/s).
        cross: Index of the waypoint where the crossing leg starts (the kerb); None = no
            crossing.
        conflict_s: Arc length of the ego path where the crossing leg cuts it.
        gap_s: Critical gap: the smallest ego time-to-arrival accepted to start crossing (s).
        hurry: Speed factor when hurrying to beat the ego vehicle.
        group: Group id (members share the leader's decisions); None = alone.
        leader: Whether this member decides for its group.
    """

    waypoints: np.ndarray
    t_start: float
    speed: float
    cross: int | None = None
    conflict_s: float | None = None
    gap_s: float = 4.0
    hurry: float = 1.4
    group: int | None = None
    leader: bool = True


@dataclass
class _Ped:
    plan: PedPlan
    p: np.ndarray
    v: np.ndarray
    i: int = 1
    mode: str = "pending"
    wait_until: float = 0.0
    waited: float = 0.0


def _path_at(path: np.ndarray, s: float) -> tuple[float, float, float]:
    return (
        float(np.interp(s, path[:, 0], path[:, 1])),
        float(np.interp(s, path[:, 0], path[:, 2])),
        float(np.interp(s, path[:, 0], path[:, 3])),
    )


def curve_speed_limit(path: np.ndarray, v_des: float, a_lat: float, b: float) -> np.ndarray:
    """Speed limit along the path: curvature-limited, with braking ahead of curves."""
    ds = np.gradient(path[:, 0])
    kappa = np.abs(np.gradient(path[:, 3])) / np.maximum(ds, 1e-6)
    limit = np.minimum(v_des, np.sqrt(a_lat / np.maximum(kappa, 1e-6)))
    # backward pass: v² ≤ v_next² + 2 b ds (reach every curve at its speed)
    for k in range(len(limit) - 2, -1, -1):
        limit[k] = min(limit[k], np.sqrt(limit[k + 1] ** 2 + 2 * b * ds[k]))
    return limit


def _ego_eta(conflict_s: float, s: float, v: float) -> float:
    """Time until the ego's front reaches ``conflict_s`` (inf once its rear has passed)."""
    gap = conflict_s - (s + FRONT)
    if gap < -(FRONT + REAR + 1.0):
        return float("inf")
    if gap <= 0:
        return 0.0
    return gap / max(v, 0.1)


def _lateral(
    path_xy: np.ndarray, path: np.ndarray, p: np.ndarray, lo: int = 0, hi: int | None = None
) -> tuple[float, float]:
    """(arc length, signed lateral offset) of ``p`` w.r.t. the path samples ``lo:hi``."""
    seg = path_xy[lo:hi]
    k = lo + int(np.argmin((seg[:, 0] - p[0]) ** 2 + (seg[:, 1] - p[1]) ** 2))
    yaw = path[k, 3]
    d = p - path_xy[k]
    return float(path[k, 0]), float(-np.sin(yaw) * d[0] + np.cos(yaw) * d[1])


def simulate(
    ego_plan: EgoPlan,
    peds: list[PedPlan],
    duration_s: float,
    rng: np.random.Generator,
    tau_s: float = 0.7,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step the ego vehicle and the pedestrians together.

    Args:
        ego_plan: The ego's route and style.
        peds: The pedestrians' plans.
        duration_s: Simulated time (s).
        rng: Random generator (yield decisions, small gait noise).
        tau_s: Pedestrian relaxation time (s).

    Returns:
        ``t (T,)``, ego ``(T, 5)`` x, y, yaw, speed, yaw rate, and pedestrians ``(T, P, 2)``
        (NaN before a pedestrian appears and after it finished its plan).
    """
    path = ego_plan.path
    path_xy = path[:, 1:3]
    limit = curve_speed_limit(path, ego_plan.v_des, ego_plan.a_lat, ego_plan.b_comf)
    t = np.arange(0.0, duration_s + STEP / 2, STEP)
    ego = np.zeros((len(t), 5))
    out = np.full((len(t), len(peds), 2), np.nan)
    agents = [_Ped(pl, pl.waypoints[0].astype(float), np.zeros(2)) for pl in peds]
    s = 0.0
    v = ego_plan.v0 if ego_plan.v0 is not None else float(limit[0])
    stops = sorted(ego_plan.stop_s)
    stopped_since: float | None = None
    yield_to: dict[int, bool] = {}
    leaders = {pl.group: j for j, pl in enumerate(peds) if pl.group is not None and pl.leader}
    for n, now in enumerate(t):
        # ---------------------------------------------------------------- pedestrians
        live = [b.p for b in agents if b.mode not in ("pending", "done")]
        active = np.array(live) if live else np.zeros((0, 2))
        for j, a in enumerate(agents):
            pl = a.plan
            if a.mode == "pending":
                if now < pl.t_start:
                    continue
                a.mode = "walk"
                a.v = pl.speed * _unit(pl.waypoints[1] - a.p)
            if a.mode == "done":
                continue
            speed = pl.speed
            target = pl.waypoints[a.i]
            if pl.cross is not None and a.i == pl.cross + 1:
                cs = pl.conflict_s
                eta = float("inf") if cs is None else _ego_eta(cs, s, v)
                clear = (np.linalg.norm(pl.waypoints[pl.cross + 1] - a.p) / 2 + CORRIDOR) / speed
                lead = agents[leaders[pl.group]] if pl.group in leaders else a
                if a.mode == "walk" and np.linalg.norm(a.p - pl.waypoints[pl.cross]) < 0.6:
                    a.mode = "wait"
                if a.mode == "wait":
                    a.waited += STEP
                if a.mode == "wait" and now >= a.wait_until:
                    gap_s = pl.gap_s / (1.0 + a.waited / 4.0)  # impatience: smaller gaps
                    if lead is a:
                        go = eta > gap_s or (v < 0.5 and eta > 1.0)
                    else:
                        go = lead.mode == "done" or lead.mode == "cross" or lead.i > pl.cross + 1
                    if go:
                        a.mode = "cross"
                elif a.mode == "cross" and eta < clear and eta < pl.gap_s:
                    done = np.linalg.norm(a.p - pl.waypoints[pl.cross])
                    if done < 1.0 and lead is a:
                        a.mode, a.wait_until = "wait", now + 1.0  # step back, yield
                    else:
                        speed = pl.speed * pl.hurry  # hurry to beat the vehicle
            if a.mode == "wait":
                desired = np.zeros(2)
                target = pl.waypoints[pl.cross]  # type: ignore[index]
                if np.linalg.norm(target - a.p) > 0.3:
                    desired = 0.6 * _unit(target - a.p)
            else:
                desired = speed * _unit(target - a.p)
            force = (desired - a.v) / tau_s
            if len(active) > 1:
                d = a.p - active
                dist = np.hypot(d[:, 0], d[:, 1])
                near = (dist > 1e-6) & (dist < 2.0)
                if near.any():
                    w = 2.0 * np.exp(-(dist[near] - 0.5) / 0.3) / dist[near]
                    force = force + (d[near] * w[:, None]).sum(axis=0)
            force += rng.normal(0.0, 0.02, size=2)
            norm = float(np.hypot(*force))
            if norm > 2.5:
                force *= 2.5 / norm
            a.v = a.v + force * STEP
            vn = float(np.hypot(*a.v))
            if vn > 2.6:
                a.v *= 2.6 / vn
            a.p = a.p + a.v * STEP
            if a.mode != "wait" and np.linalg.norm(pl.waypoints[a.i] - a.p) < 0.5:
                a.i += 1
                if a.mode == "cross" and pl.cross is not None and a.i > pl.cross + 1:
                    a.mode = "walk"
                if pl.cross is not None and a.i == pl.cross + 1 and a.mode == "walk":
                    a.mode = "wait"  # reached the kerb of the crossing leg
                if a.i >= len(pl.waypoints):
                    a.mode = "done"
                    continue
            out[n, j] = a.p
        # ---------------------------------------------------------------- ego vehicle
        x, y, yaw = _path_at(path, s)
        stop_at = float("inf")
        lo = int(np.searchsorted(path[:, 0], s - 20.0))
        hi = int(np.searchsorted(path[:, 0], s + 70.0)) + 1
        for j, a in enumerate(agents):
            if a.mode in ("pending", "done") or np.hypot(*(a.p - (x, y))) > 50.0:
                continue
            ps, lat = _lateral(path_xy, path, a.p, lo, hi)
            ahead = ps - (s + FRONT)
            if not -FRONT < ahead < 35.0:
                continue
            lat_next = _lateral(path_xy, path, a.p + a.v * 1.5, lo, hi)[1]
            in_corridor = abs(lat) < CORRIDOR + 0.4 or np.sign(lat) != np.sign(lat_next)
            if in_corridor and a.mode != "wait":
                stop_at = min(stop_at, ps - 2.5)
            pl = a.plan
            cs = pl.conflict_s
            if a.mode == "wait" and cs is not None and 0 < cs - s - FRONT < 25:
                if j not in yield_to:
                    yield_to[j] = bool(rng.random() < ego_plan.courtesy)
                if yield_to[j]:
                    stop_at = min(stop_at, cs - 3.0)
        if stops and s + FRONT > stops[0] - 2.5 and v < 0.3:
            stopped_since = now if stopped_since is None else stopped_since
            if now - stopped_since >= ego_plan.stop_wait_s:
                stops.pop(0)
                stopped_since = None
        if stops:
            stop_at = min(stop_at, stops[0])
        v_lim = float(np.interp(s, path[:, 0], limit))
        accel = ego_plan.a_max * (1 - (v / max(v_lim, 0.1)) ** 4)
        gap = stop_at - (s + FRONT)
        if np.isfinite(gap):
            brake = 2 * np.sqrt(ego_plan.a_max * ego_plan.b_comf)
            s_star = 1.0 + v * ego_plan.headway_s + v * v / brake
            accel -= ego_plan.a_max * (s_star / max(gap, 0.2)) ** 2
        accel = float(np.clip(accel, -3.0, ego_plan.a_max))
        v_new = max(v + accel * STEP, 0.0)
        s += (v + v_new) / 2 * STEP
        ego[n] = (x, y, yaw, v, 0.0)
        v = v_new
    ego[:, 4] = np.gradient(np.unwrap(ego[:, 2]), t)
    return t, ego, out


def _unit(d: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*d))
    return d / n if n > 1e-9 else np.zeros(2)
