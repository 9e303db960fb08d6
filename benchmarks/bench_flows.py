"""Ingest flow throughput: sequential vs threads vs Dask, and a Dask cluster of 1 vs 2 workers.

Writes N synthetic bags once (LiDAR only), then runs the ingest flow on a fresh copy of them per
configuration, all in one process on Prefect's ephemeral API (the first, warm-up flow run pays
the server start and is not timed). Prints wall time, bags/s and the speed-up against the
sequential run measured in the same session.

    .venv/bin/python benchmarks/bench_flows.py [--bags 8] [--duration 2.0]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="prlp-bench-prefect-"))
os.environ.setdefault("DO_NOT_TRACK", "1")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "300")

SCENARIOS = ("crossing", "yielding", "walking_along", "mixed")


def write_bags(out: Path, n: int, duration: float) -> list[Path]:
    from prlp.sim.drive import DriveOptions, write_drive

    opts = DriveOptions(camera_hz=0, image="none", detections=False)
    bags = []
    for i in range(n):
        bag = write_drive(
            out / f"drive{i:02d}.bag",
            SCENARIOS[i % 4],
            "ros1",
            seed=i,
            duration_s=duration,
            options=opts,
        )
        bag.with_name(bag.name + ".truth.parquet").unlink(missing_ok=True)
        bags.append(bag)
    return bags


def run(bags: list[Path], work: Path, name: str, overrides: dict) -> tuple[float, int]:
    from flows.ingest import ingest

    root = work / name
    landing = root / "data" / "landing"
    landing.mkdir(parents=True)
    for bag in bags:
        shutil.copy2(bag, landing / bag.name)
    overrides = {"orchestration.dvc_add": False, **overrides}
    start = time.perf_counter()
    summary = ingest(str(root), overrides=overrides)
    elapsed = time.perf_counter() - start
    assert len(summary.ingested) == len(bags), summary.message
    return elapsed, summary.tracks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=int, default=8)
    parser.add_argument("--duration", type=float, default=2.0, help="drive length (s)")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="prlp-bench-flows-"))
    try:
        t0 = time.perf_counter()
        bags = write_bags(work / "bags", args.bags, args.duration)
        mib = sum(b.stat().st_size for b in bags) / 2**20
        print(f"{len(bags)} bags, {mib:.0f} MiB, written in {time.perf_counter() - t0:.1f} s")
        run(bags[:1], work, "warm-up", {"orchestration.task_runner": "sequential"})
        configs = [
            ("sequential", {"orchestration.task_runner": "sequential"}),
            (
                "threads (2)",
                {"orchestration.task_runner": "threads", "orchestration.max_workers": 2},
            ),
            (
                "dask local, 1 worker",
                {"orchestration.task_runner": "dask", "orchestration.max_workers": 1},
            ),
            (
                "dask local, 2 workers",
                {"orchestration.task_runner": "dask", "orchestration.max_workers": 2},
            ),
        ]
        rows = []
        for name, overrides in configs:
            elapsed, tracks = run(bags, work, name.replace(" ", "_").replace(",", ""), overrides)
            rows.append((name, elapsed, tracks))
        base = rows[0][1]
        print(f"\n{'runner':<24}{'wall s':>9}{'bags/s':>9}{'vs seq':>9}{'track rows':>12}")
        for name, elapsed, tracks in rows:
            rate, ratio = len(bags) / elapsed, base / elapsed
            print(f"{name:<24}{elapsed:>9.1f}{rate:>9.2f}{ratio:>8.2f}x{tracks:>12}")
        d1 = next(e for n, e, _ in rows if n == "dask local, 1 worker")
        d2 = next(e for n, e, _ in rows if n == "dask local, 2 workers")
        print(f"\nDask 2 workers vs 1 worker: {d1 / d2:.2f}x throughput (cores: {os.cpu_count()})")
        assert len({t for _, _, t in rows}) == 1, "runners disagree on the tracks"
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
