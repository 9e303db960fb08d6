"""Parallel folds: the ADE study in one process against the same study in worker processes.

Run: ``.venv/bin/python benchmarks/bench_protocol.py [--dataset kitti] [--jobs 2]``. Reads
``data/processed/<ds>/features.parquet`` if the pipeline wrote it, else imports the public
dataset from ``$PRLP_SHARED_DATA`` (default ``../shared/data``) with ``params.yaml``.

Runs :func:`prlp.trajectory.evaluate_study` (the one protocol: scene folds x repeats, both views,
``params.yaml``'s trajectory section) with ``jobs=1`` (the baseline) and ``jobs=N`` in the same
run, prints wall and CPU time (workers included) and the ratio, and checks that the two results
are identical (the folds seed themselves and are combined in fold order).
Measured 2026-12-15 on 2 cores (KITTI, default params): 110 s with 1 worker, 61 s with 2
(1.79x), identical metrics.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import pandas as pd

from prlp.config import load_params
from prlp.parallel import default_jobs, worker_cpu_seconds
from prlp.trajectory import evaluate_study

ROOT = Path(__file__).resolve().parent.parent


def features_of(name: str, params_path: Path) -> pd.DataFrame:
    """The pipeline's features of ``name``, else the public dataset imported now."""
    processed = ROOT / "data" / "processed" / name / "features.parquet"
    if processed.exists():
        return pd.read_parquet(processed)
    from prlp.datasets.kitti import load_kitti
    from prlp.datasets.vci import load_vci
    from prlp.features import compute_features

    params = load_params(params_path)
    shared = Path(os.environ.get("PRLP_SHARED_DATA", ROOT.parent / "shared" / "data"))
    if name == "kitti":
        tracks = load_kitti(shared / "kitti-tracking", params.import_)
    else:
        tracks = load_vci(shared / name, params.import_)
    return compute_features(tracks, params.features)


def timed(features: pd.DataFrame, params_path: Path, jobs: int) -> tuple[dict, float, float]:
    """The study with ``jobs`` workers: result, wall s, CPU s (this process and its workers)."""
    params = load_params(params_path)
    wall, cpu = time.perf_counter(), time.process_time() + worker_cpu_seconds()
    result = evaluate_study(features, params.trajectory, params.seed, "bench", jobs=jobs)
    return result, time.perf_counter() - wall, time.process_time() + worker_cpu_seconds() - cpu


def main() -> None:
    """Time the study with 1 and with N workers and compare the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="kitti", help="kitti | vci-dut | vci-citr")
    parser.add_argument("--jobs", type=int, default=max(2, default_jobs()))
    parser.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    args = parser.parse_args()
    features = features_of(args.dataset, args.params)
    one, wall_1, cpu_1 = timed(features, args.params, 1)
    many, wall_n, cpu_n = timed(features, args.params, args.jobs)
    same = json.dumps(one, sort_keys=True) == json.dumps(many, sort_keys=True)
    print(f"{args.dataset}: ADE study, {len(features)} states")
    print(f"  jobs=1          : {wall_1:7.1f} s wall, {cpu_1:7.1f} s CPU")
    print(f"  jobs={args.jobs:<11d}: {wall_n:7.1f} s wall, {cpu_n:7.1f} s CPU")
    print(f"  speed-up {wall_1 / wall_n:.2f}x; results identical: {same}")
    if not same:
        raise SystemExit("the parallel study differs from the sequential one")


if __name__ == "__main__":
    main()
