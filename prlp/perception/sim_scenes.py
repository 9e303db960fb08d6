"""Simulated static LiDAR scenes that train the pedestrian classifier (with the real frames).

:func:`sim_scans` ray-casts scenes of people (half of them a body and a head), poles, cars,
walls, bins, shrubs, hedges and parked bicycles, some of them see-through, for each of
:data:`SENSORS` (16, 32, 64 and 128 beams at different mounting heights); the labels are the
people's boxes. :mod:`prlp.perception.train_classifier` turns them into labelled clusters.
"""

from __future__ import annotations

import numpy as np

from prlp.perception.cluster_labels import TruthBoxes
from prlp.sim import lidar as lidar_sim
from prlp.sim.sweep import SHOULDER_RATIO

#: Share of simulated people with a companion 0.5–0.8 m away (groups the LiDAR must split).
COMPANION_RATE = 0.35

#: Simulated sensors (:class:`prlp.sim.lidar.LidarModel`): 16 beams on a low mount, the
#: simulator's default 32 beams, KITTI's HDL-64E (checked against the real scans in
#: ``tests/test_perception_sim_vs_real.py``) and a 128-beam sensor on a high mount.
SENSORS = {
    "vlp16": lidar_sim.LidarModel(
        beams=16, min_elevation_deg=-15.0, max_elevation_deg=15.0, azimuth_steps=1800,
        height_m=1.1,
    ),
    "hdl32": lidar_sim.LidarModel(),
    "hdl64": lidar_sim.LidarModel.hdl64e(1.73),
    "os128": lidar_sim.LidarModel(
        beams=128, min_elevation_deg=-22.5, max_elevation_deg=22.5, azimuth_steps=2048,
        height_m=2.0,
    ),
}  # fmt: skip


def sim_scans(
    seed: int, scenes_per_sensor: int = 3
) -> list[tuple[str, np.ndarray, np.ndarray, TruthBoxes]]:
    """Simulated static scenes: ``(name, points, lidar_to_base, pedestrian boxes)``.

    Each scene (:func:`_scene`): 6–12 people (a body of radius 0.18–0.30 m, half of them with
    a head, :func:`person_cylinders`; height 1.2–1.95 m) at 3–35 m, a third of them with a
    companion 0.5–0.8 m away; poles and bollards, cars and vans, bins, person-sized signs,
    kiosks and shrubs (1.6–2.6 m), hedges, parked bicycles and a wall, seen by each of
    :data:`SENSORS`; half the shrubs and hedges and every bicycle return only part of their
    beams (:func:`_porous`).
    Objects may overlap: a person inside a car is hidden, as behind one.
    """
    rng = np.random.default_rng(seed)
    out = []
    for name, model in SENSORS.items():
        height = model.height_m
        dirs, ring = model.rays()
        for k in range(scenes_per_sensor):
            peds, cyl, boxes = _scene(rng, height)
            wall_y = rng.choice([-1, 1]) * rng.uniform(8.0, 15.0)
            boxes.append([0.0, wall_y, 0.0, 80.0, 0.5, 0.0, 3.0, 1.0])
            b = np.array(boxes)
            kept = np.r_[np.ones(len(cyl)), b[:, 7]]
            b = b[:, :7]
            b[:, 5] -= height
            b[:, 6] -= height
            inten = rng.uniform(0.1, 0.7, size=len(cyl) + len(b))
            pts, _, lab = lidar_sim.scan(model, dirs, ring, cyl, b, inten, rng)
            if (kept < 1).any():  # see-through objects return only part of their beams
                obj = lab >= 0
                drop = obj & (rng.random(len(lab)) >= kept[np.maximum(lab, 0)])
                pts = pts[~drop]
            tf = np.eye(4)
            tf[2, 3] = height
            truth = TruthBoxes(
                peds[:, :2].copy(),
                np.zeros(len(peds)),
                2 * peds[:, 2],
                2 * peds[:, 2],
                np.full(len(peds), "pedestrian", dtype=object),
            )
            out.append((f"sim/{name}/{k}", pts, tf, truth))
    return out


def _spot(rng: np.random.Generator, lo: float = 3.0, hi: float = 35.0) -> tuple[float, float]:
    """A random ground position ``lo``–``hi`` m from the sensor."""
    r, a = rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)
    return r * np.cos(a), r * np.sin(a)


def _scene(rng: np.random.Generator, height: float) -> tuple[np.ndarray, np.ndarray, list]:
    """People ``(P, 4)`` (x, y, radius, height), all cylinders (LiDAR frame) and boxes."""
    people: list[np.ndarray] = []
    while len(people) < int(rng.integers(6, 13)):
        r, a = rng.uniform(3.0, 35.0), rng.uniform(-np.pi, np.pi)
        p = np.array([r * np.cos(a), r * np.sin(a)])
        if all(np.hypot(*(p - q[:2])) > 0.9 for q in people):
            people.append(np.r_[p, rng.uniform(0.18, 0.30), rng.uniform(1.2, 1.95)])
            if rng.uniform() < COMPANION_RATE:  # a companion walking beside
                a2 = rng.uniform(-np.pi, np.pi)
                q2 = p + rng.uniform(0.5, 0.8) * np.array([np.cos(a2), np.sin(a2)])
                if all(np.hypot(*(q2 - q[:2])) > 0.5 for q in people):
                    people.append(np.r_[q2, rng.uniform(0.18, 0.24), rng.uniform(1.2, 1.95)])
    peds = np.array(people)
    others = []  # poles, trunks, bollards
    for _ in range(int(rng.integers(4, 9))):
        others.append([*_spot(rng), rng.uniform(0.05, 0.2), 0, rng.uniform(2.5, 6)])
    for _ in range(int(rng.integers(1, 4))):
        others.append([*_spot(rng), rng.uniform(0.08, 0.15), 0, rng.uniform(0.6, 1.2)])
    cyl = np.vstack(
        [
            person_cylinders(rng, peds, height),
            np.array(others).reshape(-1, 5) - np.array([0, 0, 0, height, height]),
        ]
    )
    boxes: list[list[float]] = []
    kinds = [
        ((3, 7), (5.0, 35.0), (3.8, 5.5), (1.6, 2.0), (1.3, 2.3)),  # cars, vans
        ((2, 5), (3.0, 30.0), (0.3, 1.0), (0.3, 0.8), (0.6, 1.4)),  # bins, boxes, bollards
        ((2, 5), (3.0, 30.0), (0.3, 1.0), (0.1, 0.8), (1.6, 2.6)),  # signs, kiosks, shrubs
        ((1, 3), (4.0, 30.0), (2.0, 8.0), (0.4, 1.0), (0.5, 1.6)),  # hedges, low walls
    ]
    for count, where, length, width, top in kinds:
        for _ in range(int(rng.integers(*count))):
            yaw = rng.uniform(-np.pi, np.pi)
            boxes.append(
                [*_spot(rng, *where), yaw, rng.uniform(*length), rng.uniform(*width), 0.0,
                 rng.uniform(*top), 1.0]
            )  # fmt: skip
    _porous(rng, boxes)
    return peds, cyl, boxes


#: Porous objects (see :func:`_porous`): share of the person-sized signs, shrubs and hedges that
#: are see-through, and the share of their returns kept; parked bicycles per scene, their size
#: (length, width, top, m) and kept share.
POROUS_SHARE = 0.5
POROUS_KEEP = (0.1, 0.5)
BICYCLES = (1, 4)
BICYCLE_SIZE = ((1.5, 1.8), (0.4, 0.6), (0.9, 1.15))
BICYCLE_KEEP = (0.15, 0.45)


def _porous(rng: np.random.Generator, boxes: list) -> None:
    """Make some shrubs and hedges see-through and add parked bicycles (in place).

    Real foliage, fences and bicycles return only part of the beams that cross them: their
    clusters are sparser than a body's at the same range (``log_fill``), which the solid
    simulated objects never show. Each box's last value is the share of its returns kept.
    """
    for b in boxes:
        shrub_or_hedge = b[4] <= 1.0 and (b[6] >= 1.6 or b[3] >= 2.0)
        if shrub_or_hedge and rng.uniform() < POROUS_SHARE:
            b[7] = rng.uniform(*POROUS_KEEP)
    length, width, top = BICYCLE_SIZE
    for _ in range(int(rng.integers(*BICYCLES))):
        boxes.append(
            [*_spot(rng, 3.0, 30.0), rng.uniform(-np.pi, np.pi), rng.uniform(*length),
             rng.uniform(*width), 0.0, rng.uniform(*top), rng.uniform(*BICYCLE_KEEP)]
        )  # fmt: skip


#: A simulated person: a body up to the drive simulator's ``SHOULDER_RATIO`` × its height
#: (:mod:`prlp.sim.sweep`), and a head of radius ``HEAD_RADIUS_M`` above it, so that a cluster
#: narrows at the top as a real one does (head breadth ≈ 0.15–0.2 m with hair).
HEAD_RADIUS_M = (0.08, 0.11)
#: Share of simulated people with a head; the rest are plain cylinders: a real person's head
#: and shoulders do not always show in a scan (hoods, bags, arms, carried things, coarse
#: vertical resolution). The drive simulator's people (:mod:`prlp.sim.drive`) all have heads.
HEAD_SHARE = 0.5


def person_cylinders(
    rng: np.random.Generator, peds: np.ndarray, height: float, head_share: float = HEAD_SHARE
) -> np.ndarray:
    """Cylinders ``(x, y, radius, z0, z1)`` (LiDAR frame) of people ``(x, y, radius, height)``.

    A person with a head (share ``head_share``) is a body up to :data:`SHOULDER_RATIO` ×
    its height and a head cylinder above; the others are one cylinder.
    """
    z0 = np.full(len(peds), -height)
    top = peds[:, 3] - height
    head = rng.uniform(size=len(peds)) < head_share
    shoulder = np.where(head, SHOULDER_RATIO * peds[:, 3] - height, top)
    body = np.column_stack([peds[:, :3], z0, shoulder])
    head_r = rng.uniform(*HEAD_RADIUS_M, size=len(peds))
    heads = np.column_stack([peds[:, :2], head_r, shoulder, top])[head]
    return np.vstack([body, heads])
