"""Perception + tracking time per frame on a 64-beam scan (~120k points) with 10 pedestrians.

Scans are ray-cast with the project's simulated HDL-64E (:meth:`prlp.sim.lidar.LidarModel.hdl64e`,
checked against KITTI's real scans; ``--beams 32``: the HDL-32E): ground, 10 pedestrians walking
along a street within ~20 m, poles, parked cars and building fronts on both sides (so that the
upward beams return, as in a city). With the shared data present, the real KITTI HDL-64E scan
000076 (114k points, 8 pedestrians) is timed too. Measured on one core:

* ``prlp``: the whole per-frame path of ``perceive`` — ground removal, clustering, pedestrian
  test, tracking (``FramePerception`` + ``PedestrianTracker``);
* baseline: scikit-learn DBSCAN (eps 0.3 m, min_samples 5) on the raw cloud cropped to the same
  range, i.e. the clustering step alone done the common way;
* reference: bare decode cost, a copy of the PointCloud2 buffer into float32 x, y, z, i.

Prints median and p99 ms per frame, the real-time factor at the paper's 6.5 fps
(frame period / median time; the target is ≥ 10×, i.e. ≤ 15.4 ms of the 154 ms frame budget),
and the baseline's ratio; ``min`` is the least contended time
and ``CPU`` the median CPU time of this process (both robust to a shared machine). Run:
``.venv/bin/python benchmarks/bench_perception.py [--frames 200] [--beams 64|32]``;
``--replay-kitti 0011,0015,0016,0017`` measures accuracy instead (:func:`replay_accuracy`;
``--replay-fusion`` fuses the drives' recorded 2-D detections).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from prlp.bags.frames import SensorFrame
from prlp.config import IngestParams
from prlp.perception.pipeline import FramePerception
from prlp.perception.tracking import PedestrianTracker, to_world
from prlp.sim.lidar import LidarModel, scan

FPS = 6.5
LIDAR_TO_BASE = np.array([[1, 0, 0, 1.5], [0, 1, 0, 0], [0, 0, 1, 1.8], [0, 0, 0, 1.0]])


def make_scans(n: int, seed: int = 0, beams: int = 64) -> list[np.ndarray]:
    """``n`` consecutive sweeps (10 Hz) of 10 walking pedestrians, poles, cars and buildings."""
    rng = np.random.default_rng(seed)
    # 64: 128k rays, ~120k returns in this street; 32: 0.136°, ~60k returns.
    model = LidarModel.hdl64e(height_m=1.8) if beams == 64 else LidarModel(azimuth_steps=2650)
    dirs, ring = model.rays()
    # Pedestrians on a 12 m wide street (in the open, 1.5 m apart at least), walking along
    # it; poles and parked cars line the street behind them.
    start = np.zeros((0, 2))
    while len(start) < 10:
        p = np.array([rng.uniform(-18.0, 20.0), rng.uniform(-5.0, 5.0)])
        if np.hypot(*p) > 5.0 and (len(start) == 0 or np.hypot(*(start - p).T).min() > 1.5):
            start = np.vstack([start, p])
    vel = np.column_stack([rng.choice([-1.3, 1.3], 10), np.zeros(10)])
    poles = np.column_stack([np.linspace(-20, 20, 6), np.tile([-6.5, 6.5], 3)])
    cars = np.array(
        [
            [x, side * 7.5, 0.0, 4.4, 1.8]
            for x, side in [(-12, 1), (-5, 1), (3, -1), (11, -1), (17, 1)]
        ]
    )
    h = model.height_m
    scans = []
    for k in range(n):
        # Walk back and forth along the street between x = -18 and 20 m.
        u = np.mod(start[:, 0] + 18.0 + vel[:, 0] * 0.1 * k, 76.0)
        walk = np.column_stack([-18.0 + np.where(u <= 38.0, u, 76.0 - u), start[:, 1]])
        peds = walk - LIDAR_TO_BASE[:2, 3]
        cyl = np.column_stack([peds, np.full(10, 0.25), np.full(10, -h), np.full(10, 1.75 - h)])
        cyl = np.vstack(
            [
                cyl,
                np.column_stack(
                    [
                        poles - LIDAR_TO_BASE[:2, 3],
                        np.full(6, 0.1),
                        np.full(6, -h),
                        np.full(6, 5.0 - h),
                    ]
                ),
            ]
        )
        boxes = np.column_stack(
            [
                cars[:, 0] - 1.5,
                cars[:, 1],
                cars[:, 2],
                cars[:, 3],
                cars[:, 4],
                np.full(len(cars), -h),
                np.full(len(cars), 1.5 - h),
            ]
        )
        if beams == 64:  # building fronts along the street and across its ends
            fronts = np.array(
                [
                    [-1.5, 14.0, 0.0, 200.0, 6.0, -h, 15.0],
                    [-1.5, -14.0, 0.0, 200.0, 6.0, -h, 15.0],
                    [80.0, 0.0, 0.0, 4.0, 22.0, -h, 15.0],
                    [-80.0, 0.0, 0.0, 4.0, 22.0, -h, 15.0],
                ]
            )
            boxes = np.vstack([boxes, fronts])
        inten = np.full(len(cyl) + len(boxes), 0.4)
        pts, _, _ = scan(model, dirs, ring, cyl, boxes, inten, rng)
        scans.append(pts)
    return scans


def timed(fn, items) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and CPU (this process) seconds of ``fn`` on each item."""
    wall, cpu = [], []
    for item in items:
        t0, c0 = time.perf_counter(), time.process_time()
        fn(item)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return np.asarray(wall), np.asarray(cpu)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--baseline-frames", type=int, default=10)
    parser.add_argument("--beams", type=int, choices=(32, 64), default=64)
    parser.add_argument(
        "--replay-kitti",
        metavar="SCENES",
        help="accuracy instead of speed: replay these KITTI tracking scenes (e.g. "
        "0011,0015,0016,0017) in the simulator's 32-beam drive and score LiDAR-only tracks",
    )
    parser.add_argument("--replay-seconds", type=float, default=6.0)
    parser.add_argument(
        "--replay-fusion",
        action="store_true",
        help="with --replay-kitti: fuse the simulator's recorded 2-D detections (default: LiDAR)",
    )
    args = parser.parse_args()
    if args.replay_kitti:
        replay_accuracy(args.replay_kitti.split(","), args.replay_seconds, args.replay_fusion)
        return
    scans = make_scans(args.frames, beams=args.beams)
    n_pts = int(np.median([len(s) for s in scans]))
    params = IngestParams()
    detect = FramePerception(params)
    tracker = PedestrianTracker(params.tracker)
    frames = [
        SensorFrame(index=k, t=0.1 * k, stamp_ns=k, points=s, lidar_to_base=LIDAR_TO_BASE)
        for k, s in enumerate(scans)
    ]
    found = []

    def ours(frame: SensorFrame) -> None:
        det = detect(frame)
        found.append(len(det))
        tracker.step(frame.index, frame.t, to_world(det.xy, (0.0, 0.0, 0.0)), det.source)

    ours(frames[0])  # warm-up (imports, first allocation)
    t_ours = timed(ours, frames)

    raw = []
    for s in scans:
        rec = np.zeros(
            len(s),
            dtype=[
                ("x", "<f4"),
                ("y", "<f4"),
                ("z", "<f4"),
                ("i", "<f4"),
                ("ring", "<u2"),
                ("time", "<f4"),
            ],
        )
        raw.append(rec.view(np.uint8).tobytes())

    def decode(buf: bytes) -> None:
        rec = np.frombuffer(
            buf,
            dtype=[
                ("x", "<f4"),
                ("y", "<f4"),
                ("z", "<f4"),
                ("i", "<f4"),
                ("ring", "<u2"),
                ("time", "<f4"),
            ],
        )
        np.column_stack([rec["x"], rec["y"], rec["z"], rec["i"]])

    t_decode = timed(decode, raw)

    from sklearn.cluster import DBSCAN

    def dbscan(points: np.ndarray) -> None:
        xyz = points[:, :3]
        xyz = xyz[np.hypot(xyz[:, 0], xyz[:, 1]) < params.max_range_m + 2]
        DBSCAN(eps=0.3, min_samples=5, n_jobs=1).fit(xyz)

    t_dbscan = timed(dbscan, scans[: args.baseline_frames])
    rows = [
        ("prlp perception + tracking (per frame)", t_ours),
        ("baseline: sklearn DBSCAN on the raw cloud", t_dbscan),
        ("reference: PointCloud2 buffer decode", t_decode),
    ]
    real = _real_kitti_frame()
    if real is not None:
        real_tracker = PedestrianTracker(params.tracker)

        def ours_real(frame: SensorFrame) -> None:
            det = detect(frame)
            real_tracker.step(frame.index, frame.t, to_world(det.xy, (0.0, 0.0, 0.0)), det.source)

        real_frames = [replace(real, index=k, t=0.1 * k) for k in range(max(args.frames // 4, 10))]
        ours_real(real_frames[0])
        rows.insert(
            1,
            (f"prlp on real KITTI 000076 ({len(real.points)} pts)", timed(ours_real, real_frames)),
        )

    period = 1.0 / FPS
    print(
        f"scan: {args.beams} beams, median {n_pts} points, 10 pedestrians; {args.frames} frames; "
        f"median {np.median(found):.0f} detections/frame (pedestrians: 10)"
    )
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(
        f"{'method':44s} {'median ms':>10s} {'p99 ms':>8s} {'min ms':>8s} {'CPU ms':>8s} "
        f"{'x real time @6.5fps':>20s} {'(CPU)':>7s} {'vs prlp':>8s}"
    )
    med_ours = np.median(t_ours[0])
    for name, (t, cpu) in rows:
        med, med_cpu = np.median(t), np.median(cpu)
        print(
            f"{name:44s} {med * 1e3:10.2f} {np.percentile(t, 99) * 1e3:8.2f} "
            f"{t.min() * 1e3:8.2f} {med_cpu * 1e3:8.2f} {period / med:20.1f} "
            f"{period / max(med_cpu, 1e-9):7.1f} {med / med_ours:8.2f}"
        )
    print(
        f"frame budget at {FPS} fps: {period * 1e3:.0f} ms; prlp median uses "
        f"{100 * med_ours / period:.1f} % of it (CPU {100 * np.median(t_ours[1]) / period:.1f} %); "
        f"target <= 10 % (>= 10x real time)"
    )


def replay_accuracy(scenes: list[str], seconds: float, fused: bool = False) -> dict[str, float]:
    """Recall/precision of tracks on replayed KITTI scenes (simulated 32 beams).

    The scenes' pedestrians (KITTI tracking labels under the shared data) walk the simulator's
    world (:func:`prlp.sim.drive.write_drive`, default sensors: 32 beams); the tracks of
    :func:`prlp.perception.pipeline.perceive` are scored against the simulator's truth
    (visible, within 25 m, match within 0.75 m). Prints one line per scene and the pooled one.
    LiDAR only by default; ``fused``: the drives record the simulator's 2-D detections (the
    true boxes, 10 % missed, ±2 px: a good detector) and the default ``auto`` detector fuses them.
    """
    import tempfile
    from pathlib import Path

    import pandas as pd

    from prlp.bags.stream import iter_frames
    from prlp.config import ImportParams
    from prlp.datasets import load_kitti
    from prlp.paths import shared_data_dir
    from prlp.perception.evaluate import evaluate_tracks
    from prlp.perception.pipeline import perceive
    from prlp.sim.drive import DriveOptions, truth_path, write_drive

    tracks = load_kitti(shared_data_dir() / "kitti-tracking", ImportParams())
    keys = ("gt", "tp", "fp", "fn", "idsw")
    total = dict.fromkeys(keys, 0.0)
    sq = 0.0
    # Recall of the pedestrians the scan shows with at least this many points (the truth counts
    # a pedestrian with a single return as visible); fewer-point ones are neither hit nor miss.
    by_points = {k: dict.fromkeys(("gt", "tp", "fp"), 0.0) for k in (4, 10, 20)}
    with tempfile.TemporaryDirectory() as tmp:
        for scene in scenes:
            bag = write_drive(
                Path(tmp) / f"{scene}.mcap", tracks, "mcap", seed=0, duration_s=seconds,
                scene=scene, options=DriveOptions(detections=fused),
            )  # fmt: skip
            truth = pd.read_parquet(truth_path(bag))
            params = IngestParams(detector="auto" if fused else "lidar")
            pred = perceive(iter_frames(bag), params, scene=scene)
            m = evaluate_tracks(pred, truth, max_distance=0.75, max_range=25.0)
            print(scene, " ".join(f"{k} {m[k]:.3f}" for k in (*keys, "recall", "precision")))
            for k in keys:
                total[k] += m[k]
            sq += m["rmse"] ** 2 * m["tp"] if m["tp"] else 0.0
            for least, acc in by_points.items():
                seen = truth.assign(_seen=truth["visible"] & (truth["n_points"] >= least))
                mk = evaluate_tracks(
                    pred, seen, max_distance=0.75, max_range=25.0, visibility_column="_seen"
                )
                for k in acc:
                    acc[k] += mk[k]
    tp = total["tp"]
    total["recall"] = tp / total["gt"] if total["gt"] else float("nan")
    total["precision"] = tp / (tp + total["fp"]) if tp + total["fp"] else float("nan")
    total["rmse"] = float(np.sqrt(sq / tp)) if tp else float("nan")
    print("pooled", " ".join(f"{k} {v:.3f}" for k, v in total.items()))
    for least, acc in by_points.items():
        tp_k = acc["tp"]
        recall = tp_k / acc["gt"] if acc["gt"] else float("nan")
        precision = tp_k / (tp_k + acc["fp"]) if tp_k + acc["fp"] else float("nan")
        print(f"pooled, pedestrians with >= {least} points: gt {acc['gt']:.0f} "
              f"recall {recall:.3f} precision {precision:.3f}")  # fmt: skip
    return total


def _real_kitti_frame() -> SensorFrame | None:
    """The real KITTI scan 000076 as a frame, when the shared data is present."""
    from prlp.paths import shared_data_dir
    from prlp.perception.kitti_object import read_frame

    scan = shared_data_dir() / (
        "sensors/kitti-object-viskittiwaymo-000076/training/velodyne/000076.bin"
    )
    if not scan.is_file():
        return None
    return read_frame(scan, image=False).sensor_frame(0, with_image=False)


if __name__ == "__main__":
    main()
