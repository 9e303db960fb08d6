"""A synthetic fleet: interactive scenes as worlds (for bags) or directly as tracks tables.

:func:`scene_world` simulates one scene (:mod:`prlp.sim.scenes` layout, :mod:`prlp.sim.agents`
behaviour) and returns a :class:`prlp.sim.world.World` (100 Hz, with buildings and clutter),
which :func:`prlp.sim.drive.write_drive` records as a bag (scenario names ``urban`` and
``campus``). :func:`fleet_tracks` runs many scenes and returns what perception would have made of
them, as a TRACKS table: the pedestrians within ``max_range_m`` of the vehicle (all around, as
the LiDAR sees them) in the vehicle frame at 10 Hz, with Gaussian position noise — the fleet
history of a data lake, drives perceived on earlier nights.

A scene's seed decides everything; scene ``i`` of a fleet uses ``seed + i``; its kind and
maneuver are drawn from that seed (``kinds`` weights them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from prlp.sim.agents import simulate
from prlp.sim.scenes import BUILDERS, KINDS, MANEUVERS
from prlp.sim.world import DT, Box, World, add_clutter, check_request


def _simulate(kind: str, seed: int, duration_s: float, maneuver: str | None):
    check_request(("scene kind", kind, KINDS), maneuver, MANEUVERS, duration_s, duration_of="scene")
    rng = np.random.default_rng(seed)
    ego_plan, plans, layout = BUILDERS[kind](rng, duration_s, maneuver)
    t, ego, peds = simulate(ego_plan, plans, duration_s + 0.2, rng)
    return rng, t, ego, peds, layout


def _blocks(kind: str, x_j: float) -> list[Box]:
    """Buildings: four corner blocks around the intersection (urban) or far off the road."""
    off = 10.0 if kind == "urban" else 16.0
    out = []
    for x0, x1 in ((-80.0, x_j - off), (x_j + off, x_j + 250.0)):
        for y in (off + 8.0, -(off + 8.0)):
            out.append(Box((x0 + x1) / 2, y, 0.0, x1 - x0, 16.0, 10.0, "building"))
    return out


def scene_world(kind: str, seed: int, duration_s: float, maneuver: str | None = None) -> World:
    """Simulate one interactive scene as a world (100 Hz, buildings and clutter).

    Args:
        kind: ``urban`` or ``campus``.
        seed: Random seed of the scene.
        duration_s: Length (s).
        maneuver: ``straight``, ``right_turn`` or ``left_turn``; None = drawn from the seed.

    Raises:
        InputError: Unknown kind or maneuver, or a non-positive duration.
    """
    rng, t10, ego10, peds10, layout = _simulate(kind, seed, duration_s, maneuver)
    t = np.arange(0.0, duration_s + 1.0 + DT / 2, DT)
    tt = np.minimum(t, t10[-1])
    ego = np.column_stack(
        [np.interp(tt, t10, np.unwrap(ego10[:, 2]) if c == 2 else ego10[:, c]) for c in range(5)]
    )
    peds = np.full((len(t), peds10.shape[1], 2), np.nan)
    for j in range(peds10.shape[1]):
        ok = np.isfinite(peds10[:, j, 0])
        if ok.sum() < 2:
            continue
        tj = t10[ok]
        present = (tt >= tj[0]) & (tt <= tj[-1])
        for c in range(2):
            peds[present, j, c] = np.interp(tt[present], tj, peds10[ok, j, c])
    world = World(
        t=t,
        ego=ego,
        peds=peds,
        heights=rng.uniform(1.55, 1.9, size=peds.shape[1]),
        radii=rng.uniform(0.22, 0.28, size=peds.shape[1]),
        ped_ids=[f"ped{j}" for j in range(peds.shape[1])],
        name=f"{kind}_{seed}",
    )
    world.boxes.extend(_blocks(kind, layout["x_j"]))
    add_clutter(world, rng)
    return world


def scene_tracks(
    kind: str,
    seed: int,
    duration_s: float,
    *,
    scene: str,
    maneuver: str | None = None,
    max_range_m: float = 25.0,
    noise_m: float = 0.03,
    dataset: str = "bags",
) -> pd.DataFrame:
    """One scene as perception would report it: a TRACKS table at 10 Hz (see the module doc)."""
    _, t, ego, peds, _ = _simulate(kind, seed, duration_s, maneuver)
    noise = np.random.default_rng(seed + 104_729)
    n = int(np.floor(duration_s * 10 + 1e-9))
    rows = []
    for j in range(peds.shape[1]):
        p = peds[:n, j]
        ok = np.isfinite(p[:, 0])
        if not ok.any():
            continue
        c, s = np.cos(ego[:n, 2]), np.sin(ego[:n, 2])
        d = p - ego[:n, :2]
        x = c * d[:, 0] + s * d[:, 1]
        y = -s * d[:, 0] + c * d[:, 1]
        keep = ok & (np.hypot(x, y) <= max_range_m)
        idx = np.flatnonzero(keep)
        if len(idx) < 3:
            continue
        rows.append(
            pd.DataFrame(
                {
                    "dataset": dataset,
                    "scene": scene,
                    "track_id": f"{scene}/ped{j}",
                    "frame": idx.astype("int64"),
                    "t": np.round(t[idx], 9),
                    "x": x[idx] + noise.normal(0, noise_m, len(idx)),
                    "y": y[idx] + noise.normal(0, noise_m, len(idx)),
                    "ego_speed": ego[idx, 3],
                    "ego_yaw_rate": ego[idx, 4],
                    "source": "fleet-history",
                }
            )
        )
    if not rows:
        from prlp.schema import empty

        return empty("tracks")
    return pd.concat(rows, ignore_index=True)


def fleet_tracks(
    scenes: int,
    seed: int,
    duration_s: float = 30.0,
    *,
    kinds: Sequence[str] = KINDS,
    prefix: str = "history",
    max_range_m: float = 25.0,
    noise_m: float = 0.03,
    dataset: str = "bags",
) -> pd.DataFrame:
    """``scenes`` scenes (scene ``i``: seed ``seed + i``, kind cycling through ``kinds``).

    Returns:
        One TRACKS table; scene names are ``<prefix>_<i:04d>_<kind>``.
    """
    parts = []
    for i in range(scenes):
        kind = kinds[i % len(kinds)]
        name = f"{prefix}_{i:04d}_{kind}"
        parts.append(
            scene_tracks(
                kind,
                seed + i,
                duration_s,
                scene=name,
                max_range_m=max_range_m,
                noise_m=noise_m,
                dataset=dataset,
            )
        )
    parts = [p for p in parts if len(p)]
    if not parts:
        from prlp.schema import empty

        return empty("tracks")
    return pd.concat(parts, ignore_index=True)
