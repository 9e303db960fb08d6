"""Fit the LiDAR pedestrian classifier on real labelled KITTI frames plus simulated scans.

Samples are the plausible clusters (:class:`prlp.perception.features.Clusters`) of

* every labelled KITTI object frame under a folder
  (:func:`prlp.perception.kitti_object.find_scans`), labelled by the share of their points in
  the labelled 3-D boxes
  (:func:`prlp.perception.cluster_labels.label_clusters`); negatives only in the camera's view
  (labels exist only there) and outside ``DontCare`` boxes;
* simulated static scenes (:func:`sim_scans`) of four sensors — 16, 32, 64 and 128 beams, at
  different heights and resolutions — with people (cylinders), poles, cars, walls, bins and
  hedges.

The model is a class-balanced, L2-regularised logistic regression on standardised
:data:`FEATURES`; real samples weigh ``real_weight`` times a simulated one, so the real frames are
not drowned by the simulator's. :func:`leave_one_frame_out` gives held-out figures: each real
frame is scored by a model trained without it. ``python -m prlp.perception.train_classifier
FOLDER`` retrains and writes the shipped JSON.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prlp.config import LidarParams
from prlp.perception import lidar
from prlp.perception.classifier import SHIPPED, PedestrianModel, feature_matrix
from prlp.perception.cluster_labels import TruthBoxes, label_clusters
from prlp.perception.kitti_object import KittiFrame, find_scans, in_camera_view, read_frame
from prlp.sim import lidar as lidar_sim

#: Model inputs: sensor-independent shape features (no raw point count, no raw intensity, whose
#: scales differ across sensors), with squares so that bands are expressible, and the headroom
#: below the highest beam (a pole near a 64-beam sensor, cut at +2°, looks 2 m tall).
FEATURES = (
    "top",
    "top^2",
    "bottom",
    "extent",
    "h_std",
    "width",
    "width^2",
    "depth_std",
    "thickness",
    "footprint",
    "log_fill",
    "log_fill^2",
    "headroom",
)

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


@dataclass(frozen=True)
class Samples:
    """Labelled cluster samples.

    Attributes:
        x: ``(S, F)`` feature matrix (:data:`FEATURES`).
        y: ``(S,)`` 1 = pedestrian, 0 = other.
        group: ``(S,)`` source frame name of each sample (real frame or simulated scene).
        real: ``(S,)`` whether the sample comes from a real frame.
    """

    x: np.ndarray
    y: np.ndarray
    group: np.ndarray
    real: np.ndarray

    @staticmethod
    def concat(parts: list[Samples]) -> Samples:
        """Stack sample sets."""
        parts = [p for p in parts if len(p.y)]
        if not parts:
            return Samples(
                np.zeros((0, len(FEATURES))), np.zeros(0), np.zeros(0, object), np.zeros(0, bool)
            )
        return Samples(
            np.vstack([p.x for p in parts]),
            np.concatenate([p.y for p in parts]),
            np.concatenate([p.group for p in parts]),
            np.concatenate([p.real for p in parts]),
        )


def kitti_boxes(frame: KittiFrame) -> TruthBoxes:
    """Person-like labelled boxes of a KITTI frame."""
    kinds = {"Pedestrian": "pedestrian", "Cyclist": "cyclist", "Person_sitting": "person"}
    objs = [o for o in frame.objects if o.kind in kinds]
    return TruthBoxes(
        np.array([o.xy for o in objs]).reshape(-1, 2),
        np.array([o.yaw for o in objs]),
        np.array([o.size[2] for o in objs]),
        np.array([o.size[1] for o in objs]),
        np.array([kinds[o.kind] for o in objs], dtype=object),
    )


def _rules(params: LidarParams) -> LidarParams:
    return params.model_copy(update={"decision": "rules"})


def frame_samples(frame: KittiFrame, params: LidarParams, max_range: float = 40.0) -> Samples:
    """Labelled clusters of one real frame (negatives only in the camera's view)."""
    from prlp.perception.fusion import project

    scan = lidar.segment(frame.points, frame.lidar_to_base, _rules(params), max_range)
    cl = scan.clusters
    y = label_clusters(scan, kitti_boxes(frame))
    keep = y >= 0
    view = in_camera_view(cl.centre, frame.camera)
    dontcare = np.array([o.box for o in frame.objects if o.kind == "DontCare"]).reshape(-1, 4)
    if len(dontcare) and len(cl):
        uv, depth = project(np.column_stack([cl.centre, np.full(len(cl), -0.4)]), frame.camera)
        in_dc = (
            (uv[:, None, 0] >= dontcare[None, :, 0])
            & (uv[:, None, 0] <= dontcare[None, :, 2])
            & (uv[:, None, 1] >= dontcare[None, :, 1] - 20)
            & (uv[:, None, 1] <= dontcare[None, :, 3] + 20)
        ).any(axis=1) & (depth > 0)
        view &= ~in_dc
    keep &= (y == 1) | view
    x = feature_matrix(cl.columns, FEATURES)[keep]
    n = int(keep.sum())
    return Samples(x, y[keep].astype(float), np.full(n, frame.name, object), np.ones(n, bool))


def sim_scans(
    seed: int, scenes_per_sensor: int = 3
) -> list[tuple[str, np.ndarray, np.ndarray, TruthBoxes]]:
    """Simulated static scenes: ``(name, points, lidar_to_base, pedestrian boxes)``.

    Each scene (:func:`_scene`): 6–12 people (cylinders, radius 0.18–0.30 m, height 1.2–1.95 m)
    at 3–35 m, a third of them with a companion 0.5–0.8 m away; poles and bollards, cars and
    vans, bins, person-sized signs, kiosks and shrubs (1.6–2.6 m), hedges and a wall, seen by
    each of :data:`SENSORS`. Objects may overlap: a person inside a car is hidden, as behind
    one.
    """
    rng = np.random.default_rng(seed)
    out = []
    for name, model in SENSORS.items():
        height = model.height_m
        dirs, ring = model.rays()
        for k in range(scenes_per_sensor):
            peds, cyl, boxes = _scene(rng, height)
            wall_y = rng.choice([-1, 1]) * rng.uniform(8.0, 15.0)
            boxes.append([0.0, wall_y, 0.0, 80.0, 0.5, 0.0, 3.0])
            b = np.array(boxes)
            b[:, 5] -= height
            b[:, 6] -= height
            inten = rng.uniform(0.1, 0.7, size=len(cyl) + len(b))
            pts, _, _ = lidar_sim.scan(model, dirs, ring, cyl, b, inten, rng)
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
            np.column_stack([peds[:, :3], np.full(len(peds), -height), peds[:, 3] - height]),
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
                 rng.uniform(*top)]
            )  # fmt: skip
    return peds, cyl, boxes


def sim_samples(seed: int, params: LidarParams, scenes_per_sensor: int = 3) -> Samples:
    """Labelled clusters of :func:`sim_scans` (all around: the simulator labels everything)."""
    parts = []
    for name, pts, tf, truth in sim_scans(seed, scenes_per_sensor):
        scan = lidar.segment(pts, tf, _rules(params), 40.0)
        y = label_clusters(scan, truth)
        keep = y >= 0
        x = feature_matrix(scan.clusters.columns, FEATURES)[keep]
        n = int(keep.sum())
        parts.append(Samples(x, y[keep].astype(float), np.full(n, name, object), np.zeros(n, bool)))
    return Samples.concat(parts)


def real_frames(folder: Path) -> list[KittiFrame]:
    """Every labelled KITTI object frame under ``folder`` (without images)."""
    return [read_frame(s, image=False, root=folder) for s in find_scans(folder)]


def fit(
    samples: Samples,
    *,
    real_weight: float = 2.0,
    c: float = 1.0,
    threshold: float = 0.5,
    info: dict[str, Any] | None = None,
) -> PedestrianModel:
    """Class-balanced, L2-regularised logistic regression on standardised features."""
    from sklearn.linear_model import LogisticRegression

    x, y = samples.x, samples.y
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    w = np.where(samples.real, real_weight, 1.0)
    pos, neg = w[y == 1].sum(), w[y == 0].sum()  # balance the classes by weight
    w = np.where(y == 1, w / max(pos, 1e-9), w / max(neg, 1e-9)) * (pos + neg) / 2
    clf = LogisticRegression(C=c, max_iter=5000)
    clf.fit((x - mean) / scale, y, sample_weight=w)
    return PedestrianModel(
        FEATURES, mean, scale, clf.coef_[0].copy(), float(clf.intercept_[0]), threshold, info or {}
    )


def leave_one_frame_out(
    frames: list[KittiFrame],
    sim: Samples,
    params: LidarParams,
    *,
    max_range: float = 25.0,
    max_distance: float = 1.0,
    real_weight: float = 2.0,
    threshold: float = 0.5,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Held-out detection figures: each real frame scored by a model trained without it.

    Returns:
        ``(pooled, per_frame)`` as :func:`prlp.perception.evaluate.summarise` /
        :func:`~prlp.perception.evaluate.score_frame` (per frame with its ``name``).
    """
    import tempfile

    from prlp.perception.evaluate import score_frame, summarise

    per = {f.name: frame_samples(f, params) for f in frames}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, frame in enumerate(frames):
            train = Samples.concat([sim] + [s for n, s in per.items() if n != frame.name])
            model = fit(train, real_weight=real_weight, threshold=threshold)
            path = model.save(Path(tmp) / f"model{k}.json")
            p = params.model_copy(update={"decision": "model", "classifier": str(path)})
            scan = lidar.segment(frame.points, frame.lidar_to_base, p, max_range + 5.0)
            row = score_frame(
                scan.candidates.xy, frame, max_range=max_range, max_distance=max_distance
            )
            rows.append({"name": frame.name, **row})
    return summarise(rows), rows


def train(
    folder: Path, params: LidarParams, seed: int, *, evaluate: bool = True
) -> PedestrianModel:
    """Fit on every labelled frame under ``folder`` plus the simulator; held-out figures in info."""
    frames = real_frames(folder)
    sim = sim_samples(seed, params)
    real = Samples.concat([frame_samples(f, params) for f in frames])
    info: dict[str, Any] = {
        "trained_on": {
            "real_frames": [f.name for f in frames],
            "real_positive": int(real.y.sum()),
            "real_negative": int((real.y == 0).sum()),
            "sim_positive": int(sim.y.sum()),
            "sim_negative": int((sim.y == 0).sum()),
            "sim_sensors": list(SENSORS),
            "seed": seed,
        }
    }
    if evaluate and frames:
        pooled, rows = leave_one_frame_out(frames, sim, params)
        info["leave_one_frame_out"] = {"pooled": pooled, "frames": rows}
    return fit(Samples.concat([sim, real]), info=info)


def main(argv: list[str] | None = None) -> None:
    """Retrain the classifier: ``python -m prlp.perception.train_classifier FOLDER [-o OUT]``."""
    from prlp.config import load_params

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="folder with labelled KITTI object frames")
    parser.add_argument("-o", "--out", type=Path, default=SHIPPED)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = parser.parse_args(argv)
    params = load_params(args.params)
    model = train(args.folder, params.ingest.lidar, params.seed)
    model.save(args.out)
    print(f"wrote {args.out}: {model.info.get('leave_one_frame_out', {}).get('pooled')}")


if __name__ == "__main__":
    main()
