"""LiDAR detection across sensors on real scans: KITTI's 64 beams thinned to 32 and 16.

The shared data holds real scans of one sensor only (KITTI's HDL-64E). Keeping every 2nd or
4th ring of them (:func:`prlp.perception.scan_geometry.ring_index`) gives real scans of a
32- and a 16-beam sensor with the same scene, labels and mounting: what the detector loses
on a sparser real sensor, measured against the full scans in the same run. Every real frame, the
held-out classifiers' real training frames (labelled and pedestrian-free) included, is thinned
alike (the held-out protocol of ``prlp perception evaluate``: the classifier is refitted without
the scored frame, on the simulator's scans plus the other real frames; the simulator's scans
keep their own beam count).

Run: ``.venv/bin/python benchmarks/bench_perception_beams.py [--keep 1 2 4] [--shipped]``.
Needs the shared data (``$PRLP_SHARED_DATA``, default ``../shared/data``).

Measured 2026-12-22 (9 labelled frames, 17 pedestrians within 25 m in the camera's view,
held out, every real frame thinned alike): 64 beams recall 0.941, precision 0.762 (tp 16, fp 5);
32 beams 0.706 / 0.600 (recall x0.75, precision x0.79 of 64); 16 beams 0.588 / 0.435 (x0.62,
x0.57). With the shipped classifier (fitted on the full scans, so the 64-beam row is in-sample)
recall holds at 0.941 on 32 beams (0.882 on 16) but precision falls from 0.800 to 0.593 (0.385):
sparser background objects look more like people. The detector does not yet hold across sensors
on real scans.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable

from prlp.config import load_params
from prlp.paths import shared_data_dir
from prlp.perception.kitti_eval import evaluate_kitti
from prlp.perception.kitti_object import KittiFrame
from prlp.perception.scan_geometry import ring_index


def thinning(keep: int) -> Callable[[KittiFrame], KittiFrame] | None:
    """A frame transform keeping every ``keep``-th ring of a scan (None: the full scan)."""
    if keep == 1:
        return None

    def thin(frame: KittiFrame) -> KittiFrame:
        return dataclasses.replace(frame, points=frame.points[ring_index(frame.points) % keep == 0])

    return thin


def main() -> int:
    """Score the LiDAR detector on the real frames at each thinning; print and return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--shipped", action="store_true", help="the shipped classifier")
    args = parser.parse_args()
    folder = shared_data_dir() / "sensors"
    if not folder.is_dir():
        print(f"shared data not found at {folder} (set PRLP_SHARED_DATA)", file=sys.stderr)
        return 1
    params = load_params()
    results = {}
    for keep in args.keep:
        # the scored frames and the held-out classifiers' real training frames are thinned alike
        start = time.perf_counter()
        out = evaluate_kitti(
            folder,
            params.ingest,
            seed=params.seed,
            modes=("lidar",),
            held_out=not args.shipped,
            transform=thinning(keep),
        )
        pooled = out["lidar"]["pooled"]
        results[keep] = pooled
        print(
            f"every {keep} ring(s) (~{64 // keep} beams): recall {pooled['recall']:.3f} "
            f"precision {pooled['precision']:.3f} RMSE {pooled['rmse']:.3f} m "
            f"(tp {pooled['tp']:g} fp {pooled['fp']:g} of {pooled['gt']:g}) "
            f"in {time.perf_counter() - start:.0f} s",
            flush=True,
        )
    if 1 in results:
        base = results[1]
        for keep, pooled in results.items():
            if keep != 1:
                print(
                    f"~{64 // keep} beams vs 64: recall x{pooled['recall'] / base['recall']:.2f}, "
                    f"precision x{pooled['precision'] / base['precision']:.2f}"
                )
    print(json.dumps({str(k): v for k, v in results.items()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
