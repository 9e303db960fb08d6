"""One LiDAR sweep of a simulated world, as the drive simulator records it.

Objects are moved into ``base_link`` (origin rear-axle midpoint, x forward, y left) at one
instant (:func:`objects_in_base`); :func:`sweep` ray-casts them with the drive's LiDAR at
:func:`lidar_xyz` (its model's mounting height) and counts the returns on every pedestrian. A
pedestrian is a body cylinder and a narrower head above it (:func:`body_and_head`).
"""

from __future__ import annotations

import numpy as np

from prlp.sim import lidar as lidar_sim
from prlp.sim.world import World

LIDAR_X = 1.5
"""The LiDAR's position ahead of the rear axle (m); its height is the model's ``height_m``."""
#: Mean LiDAR intensity of each kind of object.
INTENSITY = {"ped": 0.35, "pole": 0.5, "car": 0.7, "building": 0.25}
#: A simulated pedestrian is a body up to ``SHOULDER_RATIO`` x its height and a head above it
#: of ``HEAD_RADIUS_RATIO`` x the body radius (shoulder height ~ 0.82 x stature; head breadth
#: 0.15-0.2 m): a real scan of a person narrows at the top, a single cylinder does not.
SHOULDER_RATIO = 0.82
HEAD_RADIUS_RATIO = 0.45


def lidar_xyz(lidar: lidar_sim.LidarModel) -> tuple[float, float, float]:
    """The LiDAR's mounting position in ``base_link``: ``LIDAR_X`` ahead, at its model's height.

    One source for the ray-casting, the sensors file and ``/tf_static``: the simulated ground
    is ``height_m`` below the sensor, so the mount must be ``height_m`` above ``base_link``.
    """
    return (LIDAR_X, 0.0, float(lidar.height_m))


def to_base(ego: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World positions ``xy`` (n, 2) in the frame of the ego pose ``(x, y, yaw)``."""
    c, s = np.cos(ego[2]), np.sin(ego[2])
    d = xy - ego[:2]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def objects_in_base(world: World, ego: np.ndarray, peds_xy: np.ndarray) -> dict[str, np.ndarray]:
    """Pedestrians, poles and boxes in the base frame at one instant.

    Returns:
        ``ped_idx`` (present pedestrians), ``peds`` and ``poles`` as cylinders
        ``(x, y, radius, z0, z1)``, ``boxes`` ``(x, y, yaw, length, width, z0, z1)`` and
        ``box_kind``.
    """
    present = np.isfinite(peds_xy).all(axis=1)
    ped_idx = np.flatnonzero(present)
    ped_base = to_base(ego, peds_xy[present]) if present.any() else np.zeros((0, 2))
    poles = np.array([[p.x, p.y, p.radius, p.height] for p in world.poles]).reshape(-1, 4)
    pole_base = to_base(ego, poles[:, :2]) if len(poles) else np.zeros((0, 2))
    boxes = np.array([[b.x, b.y, b.yaw, b.length, b.width, b.height] for b in world.boxes]).reshape(
        -1, 6
    )
    box_base = to_base(ego, boxes[:, :2]) if len(boxes) else np.zeros((0, 2))
    return {
        "ped_idx": ped_idx,
        "peds": np.column_stack(
            [ped_base, world.radii[ped_idx], np.zeros(len(ped_idx)), world.heights[ped_idx]]
        ),
        "poles": np.column_stack([pole_base, poles[:, 2], np.zeros(len(poles)), poles[:, 3]]),
        "boxes": np.column_stack(
            [
                box_base,
                boxes[:, 2] - ego[2],
                boxes[:, 3],
                boxes[:, 4],
                np.zeros(len(boxes)),
                boxes[:, 5],
            ]
        ),
        "box_kind": np.array([b.kind for b in world.boxes]),
    }


def body_and_head(peds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body and head cylinders ``(x, y, radius, z0, z1)`` of pedestrians ``(x, y, r, 0, h)``."""
    bodies = peds.copy()
    bodies[:, 4] = SHOULDER_RATIO * peds[:, 4]
    heads = np.column_stack([peds[:, :2], HEAD_RADIUS_RATIO * peds[:, 2], bodies[:, 4], peds[:, 4]])
    return bodies, heads


def sweep(
    world: World,
    ego: np.ndarray,
    peds_xy: np.ndarray,
    lidar: lidar_sim.LidarModel,
    dirs: np.ndarray,
    ring: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """One sweep of ``lidar`` (at :func:`lidar_xyz`) over the world at the ego pose ``ego``.

    Args:
        world: The simulated world.
        ego: Ego pose ``(x, y, yaw)`` in the world.
        peds_xy: ``(P, 2)`` pedestrian positions in the world (NaN = absent).
        lidar: The LiDAR model.
        dirs: Ray directions (:meth:`prlp.sim.lidar.LidarModel.rays`).
        ring: Beam index of every ray.
        rng: Noise and dropout generator.

    Returns:
        Points ``(N, 4)`` in the LiDAR frame, their rings, and :func:`objects_in_base` plus
        ``ped_points`` (returns on every pedestrian of the world, head included).
    """
    obj = objects_in_base(world, ego, peds_xy)
    lx, ly, lz = lidar_xyz(lidar)
    bodies, heads = body_and_head(obj["peds"])
    cyl = np.vstack([bodies, obj["poles"], heads])
    cyl_l = cyl.copy()
    cyl_l[:, 0] -= lx
    cyl_l[:, 1] -= ly
    cyl_l[:, 3:5] -= lz
    boxes_l = obj["boxes"].copy()
    boxes_l[:, 0] -= lx
    boxes_l[:, 1] -= ly
    boxes_l[:, 5:7] -= lz
    intensity = np.concatenate(
        [
            np.full(len(bodies), INTENSITY["ped"]),
            np.full(len(obj["poles"]), INTENSITY["pole"]),
            np.full(len(heads), INTENSITY["ped"]),
            np.array([INTENSITY.get(k, 0.3) for k in obj["box_kind"]]),
        ]
    )
    points, rings, labels = lidar_sim.scan(lidar, dirs, ring, cyl_l, boxes_l, intensity, rng)
    n_points = np.bincount(labels[labels >= 0], minlength=len(cyl) + len(boxes_l))
    n_peds, first_head = len(obj["ped_idx"]), len(bodies) + len(obj["poles"])
    counts = np.zeros(len(world.ped_ids), dtype=np.int64)
    counts[obj["ped_idx"]] = n_points[:n_peds] + n_points[first_head : first_head + n_peds]
    obj["ped_points"] = counts
    return points, rings, obj
