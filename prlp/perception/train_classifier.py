"""Fit the LiDAR pedestrian classifier on real labelled KITTI frames plus simulated scans.

Samples are the plausible clusters (:class:`prlp.perception.features.Clusters`) of

* every labelled KITTI object frame under a folder
  (:func:`prlp.perception.kitti_object.find_scans`), labelled by the share of their points in
  the labelled 3-D boxes
  (:func:`prlp.perception.cluster_labels.label_clusters`); negatives only in the camera's view
  (labels exist only there) and outside ``DontCare`` boxes;
* every frame of the pedestrian-free KITTI raw drives
  (:func:`prlp.perception.kitti_raw.negative_frames`): their
  clusters in the camera's view are real negatives;
* simulated static scenes (:func:`prlp.perception.sim_scenes.sim_scans`) of four sensors —
  16, 32, 64 and 128 beams, at different heights and resolutions — with people (half of them a
  body and a head), poles, cars, walls, bins, hedges and parked bicycles, some of them
  see-through (foliage, fences, bicycles).

The model is a class-balanced, L2-regularised logistic regression on standardised
:data:`FEATURES`; real samples weigh ``real_weight`` times a simulated one, so the real frames are
not drowned by the simulator's. Its threshold is the one of :data:`THRESHOLDS` with the best
held-out F1 (:func:`held_out_fit`): the mean of the pooled detection F1 on the real frames,
each group scored by a model fitted without it, and the F1 on simulated scenes never trained on.
:func:`leave_one_frame_out` gives held-out figures: each real frame (a whole negative drive at
once) is scored by a model — threshold included — fitted without it.
``python -m prlp.perception.train_classifier FOLDER`` retrains and writes the shipped JSON.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from prlp.config import LidarParams
from prlp.perception import lidar
from prlp.perception.classifier import SHIPPED, PedestrianModel, feature_matrix
from prlp.perception.cluster_labels import TruthBoxes, label_clusters
from prlp.perception.decision import decide_with
from prlp.perception.features import Clusters
from prlp.perception.kitti_object import KittiFrame, find_scans, in_camera_view, read_frame
from prlp.perception.kitti_raw import holdout_group, negative_frames
from prlp.perception.sim_scenes import SENSORS, sim_scans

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


#: Decision thresholds tried by :func:`choose_threshold`.
THRESHOLDS = tuple(round(0.5 + 0.05 * k, 2) for k in range(10))


@dataclass(frozen=True)
class RealFrame:
    """A real frame prepared for fitting and scoring.

    Attributes:
        frame: The frame (labelled, or from a pedestrian-free drive).
        samples: Its labelled clusters (:func:`frame_samples`).
        clusters: Its plausible clusters as the detector sees them (scored with a model by
            :func:`frame_detections`).
        group: What is held out with it (:func:`holdout_group`).
    """

    frame: KittiFrame
    samples: Samples
    clusters: Clusters
    group: str


def prepare(
    frames: list[KittiFrame], params: LidarParams, max_range: float = 25.0
) -> list[RealFrame]:
    """Samples and detector clusters of every frame (segmented once, scored by many models)."""
    out = []
    for f in frames:
        scan = lidar.segment(f.points, f.lidar_to_base, _rules(params), max_range + 5.0)
        out.append(RealFrame(f, frame_samples(f, params), scan.clusters, holdout_group(f.name)))
    return out


def frame_detections(
    real: RealFrame, model: PedestrianModel, params: LidarParams, max_range: float = 25.0
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and probabilities of the candidates of ``real`` at any threshold of ``model``."""
    cand, _ = decide_with(real.clusters, params, max_range + 5.0, replace(model, threshold=0.0))
    return cand.xy, cand.score


@dataclass(frozen=True)
class SimScene:
    """A simulated validation scene (never trained on): its clusters and their labels.

    Attributes:
        clusters: Plausible clusters as the detector sees them.
        labels: :func:`~prlp.perception.cluster_labels.label_clusters` of each.
        sensor_xy: The LiDAR position (base frame).
    """

    clusters: Clusters
    labels: np.ndarray
    sensor_xy: np.ndarray


def sim_validation(
    seed: int, params: LidarParams, scenes_per_sensor: int = 1, max_range: float = 25.0
) -> list[SimScene]:
    """Scenes of :func:`sim_scans` drawn with another seed than training's (``seed + 1``)."""
    out = []
    for _, pts, tf, truth in sim_scans(seed + 1, scenes_per_sensor):
        scan = lidar.segment(pts, tf, _rules(params), max_range + 5.0)
        out.append(SimScene(scan.clusters, label_clusters(scan, truth), scan.sensor_xy))
    return out


def _f1(tp: float, fp: float, fn: float) -> float:
    """F1 score from counts (0 when there is nothing to find and nothing found)."""
    return 2 * tp / max(2 * tp + fp + fn, 1.0)


def _sim_f1(
    scenes: list[SimScene], model: PedestrianModel, params: LidarParams, max_range: float
) -> dict[float, float]:
    """Cluster-level F1 of ``model`` on validation scenes at each of :data:`THRESHOLDS`."""
    counts = {t: np.zeros(3) for t in THRESHOLDS}  # tp, fp, fn
    loose = replace(model, threshold=0.0)
    for sc in scenes:
        cl = sc.clusters
        near = np.hypot(*(cl.centre - sc.sensor_xy).T) <= max_range
        cand, _ = decide_with(cl, params, max_range + 5.0, loose)
        row = {int(c): k for k, c in enumerate(cl.ids)}
        idx = np.array([row[int(c)] for c in cand.cluster], dtype=np.int64)
        lab, ok = sc.labels[idx], near[idx]
        positives = int(((sc.labels == 1) & near).sum())
        for t in THRESHOLDS:
            on = ok & (cand.score >= t)
            tp = int((on & (lab == 1)).sum())
            counts[t] += (tp, int((on & (lab == 0)).sum()), positives - tp)
    return {t: _f1(*c) for t, c in counts.items()}


def choose_threshold(
    scored: list[tuple[RealFrame, np.ndarray, np.ndarray]],
    sim_f1: dict[float, float] | None = None,
    *,
    max_range: float = 25.0,
    max_distance: float = 1.0,
) -> float:
    """The :data:`THRESHOLDS` value with the best held-out F1 (ties: the lowest).

    ``scored`` holds ``(frame, positions, probabilities)`` of candidates found by models that
    did not see that frame (pooled real detection F1); ``sim_f1`` the F1 on simulated scenes
    never trained on (:func:`_sim_f1`). With both, their mean is maximised: the decision
    serves real sensors and the simulator's alike. 0.5 when neither has a pedestrian.
    """
    from prlp.perception.evaluate import score_frame, summarise

    best, best_f1 = 0.5, -1.0
    for t in THRESHOLDS:
        parts = []
        if scored:
            rows = [
                score_frame(xy[p >= t], r.frame, max_range=max_range, max_distance=max_distance)
                for r, xy, p in scored
            ]
            s = summarise(rows)
            if s["gt"]:
                parts.append(_f1(s["tp"], s["fp"], s["fn"]))
        if sim_f1:
            parts.append(sim_f1[t])
        if not parts:
            return 0.5
        f1 = float(np.mean(parts))
        if f1 > best_f1 + 1e-9:
            best, best_f1 = float(t), f1
    return best


def held_out_fit(
    sim: Samples,
    reals: list[RealFrame],
    params: LidarParams,
    *,
    exclude: str | None = None,
    real_weight: float = 2.0,
    validation: list[SimScene] | None = None,
    info: dict[str, Any] | None = None,
) -> PedestrianModel:
    """Fit on the simulator and every frame not in group ``exclude``; threshold by inner CV.

    The threshold is :func:`choose_threshold` on the detections of the training frames, each
    group scored by a model fitted without it (and without ``exclude``), and on the
    ``validation`` scenes (scored by the fitted model, which never saw them), so the frame
    being evaluated never shapes its own decision.
    """
    train = [r for r in reals if r.group != exclude]
    groups = sorted({r.group for r in train})
    scored = []
    for g in groups:
        inner = Samples.concat([sim] + [r.samples for r in train if r.group != g])
        model = fit(inner, real_weight=real_weight)
        for r in train:
            if r.group == g:
                scored.append((r, *frame_detections(r, model, params)))
    model = fit(Samples.concat([sim] + [r.samples for r in train]), real_weight=real_weight)
    sim_f1 = _sim_f1(validation, model, params, 25.0) if validation else None
    threshold = choose_threshold(scored, sim_f1)
    return replace(model, threshold=threshold, info=info or {})


def leave_one_frame_out(
    frames: list[KittiFrame],
    sim: Samples,
    params: LidarParams,
    *,
    max_range: float = 25.0,
    max_distance: float = 1.0,
    real_weight: float = 2.0,
    negatives: list[KittiFrame] | None = None,
    validation: list[SimScene] | None = None,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Held-out detection figures: each real frame scored by a model trained without it.

    ``negatives`` (frames of pedestrian-free drives) train and are scored too (every detection
    on them in the camera's view is a FP); a drive is held out whole. The model's threshold
    is chosen without the held-out frame (:func:`held_out_fit`, with the simulated
    ``validation`` scenes).

    Returns:
        ``(pooled, per_frame)`` as :func:`prlp.perception.evaluate.summarise` /
        :func:`~prlp.perception.evaluate.score_frame` (per frame with its ``name``).
    """
    from prlp.perception.evaluate import score_frame, summarise

    reals = prepare(frames + list(negatives or []), params, max_range)
    models: dict[str, PedestrianModel] = {}
    rows = []
    for r in reals:
        if r.group not in models:
            models[r.group] = held_out_fit(
                sim, reals, params, exclude=r.group, real_weight=real_weight, validation=validation
            )
        model = models[r.group]
        xy, p = frame_detections(r, model, params, max_range)
        row = score_frame(
            xy[p >= model.threshold], r.frame, max_range=max_range, max_distance=max_distance
        )
        rows.append({"name": r.frame.name, "threshold": model.threshold, **row})
    return summarise(rows), rows


def train(
    folder: Path, params: LidarParams, seed: int, *, evaluate: bool = True
) -> PedestrianModel:
    """Fit on every real frame under ``folder`` plus the simulator; held-out figures in info.

    Real frames: the labelled KITTI object frames and the pedestrian-free drives
    (:func:`negative_frames`). The threshold is chosen by leave-one-group-out detection F1
    (:func:`held_out_fit`).
    """
    frames = real_frames(folder)
    negatives = negative_frames(folder)
    sim = sim_samples(seed, params)
    validation = sim_validation(seed, params)
    reals = prepare(frames + negatives, params)
    real = Samples.concat([r.samples for r in reals])
    info: dict[str, Any] = {
        "trained_on": {
            "real_frames": [f.name for f in frames],
            "negative_frames": [f.name for f in negatives],
            "real_positive": int(real.y.sum()),
            "real_negative": int((real.y == 0).sum()),
            "sim_positive": int(sim.y.sum()),
            "sim_negative": int((sim.y == 0).sum()),
            "sim_sensors": list(SENSORS),
            "seed": seed,
        }
    }
    if evaluate and frames:
        pooled, rows = leave_one_frame_out(
            frames, sim, params, negatives=negatives, validation=validation
        )
        labelled = summarise_labelled(rows, {f.name for f in frames})
        info["leave_one_frame_out"] = {"pooled": labelled, "with_negatives": pooled, "frames": rows}
    return held_out_fit(sim, reals, params, validation=validation, info=info)


def summarise_labelled(rows: list[dict[str, Any]], names: set[str]) -> dict[str, float]:
    """Pooled figures of the rows of the labelled frames ``names`` only."""
    from prlp.perception.evaluate import summarise

    return summarise([r for r in rows if r["name"] in names])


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
