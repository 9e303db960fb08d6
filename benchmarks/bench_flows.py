"""Ingest flow throughput: sequential vs threads vs Dask, and a Dask cluster of 1 vs 2 workers.

Writes N synthetic bags once (LiDAR only), then runs the ingest flow on a fresh copy of them per
configuration, all in one process against one temporary Prefect API server (the warm-up run is
not timed). "dask local" includes starting the local cluster (what a flow run pays); "dask
cluster" runs on an already running cluster given by address (throughput only). Prints wall
time, bags/s and the speed-up against the sequential run measured in the same session.

    .venv/bin/python benchmarks/bench_flows.py [--bags 8] [--duration 2.0]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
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


@contextmanager
def running_cluster(workers: int) -> Iterator[str]:
    """A local Dask cluster of ``workers`` processes reporting to this process's Prefect API."""
    from distributed import Client, LocalCluster
    from prefect.settings import PREFECT_API_URL

    env = {"PREFECT_API_URL": PREFECT_API_URL.value()}
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, env=env
        ) as cluster,
        Client(cluster) as client,
    ):
        client.run(lambda: __import__("prlp.bags.ingest"))  # warm the workers' imports
        yield cluster.scheduler_address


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
        # Throughput without the cluster start: a running cluster given by address (issue 10).
        for n in (1, 2):
            with running_cluster(n) as address:
                name = f"dask cluster, {n} worker{'s' if n > 1 else ''}"
                overrides = {
                    "orchestration.task_runner": "dask",
                    "orchestration.dask_address": address,
                }
                elapsed, tracks = run(bags, work, f"cluster{n}", overrides)
            rows.append((name, elapsed, tracks))
        base = rows[0][1]
        print(f"\n{'runner':<24}{'wall s':>9}{'bags/s':>9}{'vs seq':>9}{'track rows':>12}")
        for name, elapsed, tracks in rows:
            rate, ratio = len(bags) / elapsed, base / elapsed
            print(f"{name:<24}{elapsed:>9.1f}{rate:>9.2f}{ratio:>8.2f}x{tracks:>12}")
        walls = {n: e for n, e, _ in rows}
        for kind in ("dask local", "dask cluster"):
            ratio = walls[f"{kind}, 1 worker"] / walls[f"{kind}, 2 workers"]
            print(f"{kind}: 2 workers vs 1 worker {ratio:.2f}x throughput")
        load = os.getloadavg()[0]
        print(f"(cores: {os.cpu_count()}, load average at the end: {load:.1f})")
        assert len({t for _, _, t in rows}) == 1, "runners disagree on the tracks"
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=300):  # one temporary API server
        main()
