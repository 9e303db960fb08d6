"""Ingest flow throughput: sequential vs threads vs Dask, and a Dask cluster of 1 vs 2 workers.

Writes N synthetic bags once (LiDAR only), then runs the ingest flow on a fresh copy of them per
configuration, all in one process against one temporary Prefect API server (the warm-up run is
not timed). "dask local" includes starting the local cluster (what a flow run pays); "dask
cluster" runs on an already running cluster given by address (throughput only). Prints wall
time, bags/s and the speed-up against the sequential run measured in the same session.

Incremental mode (issue 15's target): a project of N ingested bags gets one new bag and runs the
ingest flow again; the run must perceive exactly that bag, in a time independent of N. Measured
for N = 2 and N = 8 (median of ``--repeat`` new bags each), beside the old way (every bag of
the project perceived again, as the DVC stage did) timed in the same session.

    .venv/bin/python benchmarks/bench_flows.py [--mode all|incremental|runners] [--bags 8]
        [--duration 2.0] [--sizes 2 8] [--repeat 3]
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


def _counting_reads() -> list[str]:
    """Record the name of every bag the ingest reads (wraps prlp.bags.ingest.ingest_bag)."""
    import prlp.bags.ingest as ingest_module

    reads: list[str] = []
    real = ingest_module.ingest_bag

    def counting(path, *args, **kwargs):  # type: ignore[no-untyped-def]
        reads.append(Path(path).name)
        return real(path, *args, **kwargs)

    ingest_module.ingest_bag = counting  # type: ignore[assignment]
    return reads


def incremental(work: Path, sizes: list[int], repeat: int, duration: float) -> None:
    """Add one bag to a project of N ingested bags, run the ingest flow: bags read and time."""
    import statistics

    from flows.ingest import ingest

    pool = write_bags(work / "pool", max(sizes) + repeat + 1, duration)
    base, warm, extra = pool[: max(sizes)], pool[max(sizes)], pool[max(sizes) + 1 :]
    overrides = {"orchestration.dvc_add": False, "orchestration.task_runner": "sequential"}
    reads = _counting_reads()
    run(pool[:1], work, "incr-warm-up", {"orchestration.task_runner": "sequential"})
    rows = []
    for n in sizes:
        root = work / f"incr{n}"
        landing = root / "data" / "landing"
        landing.mkdir(parents=True)
        for bag in base[:n]:
            shutil.copy2(bag, landing / bag.name)
        assert len(ingest(str(root), overrides=overrides).ingested) == n  # the project
        shutil.copy2(warm, landing / warm.name)  # one untimed new bag: warm caches per project
        ingest(str(root), overrides=overrides)
        walls, read = [], []
        for bag in extra:  # the same new bags for every N
            reads.clear()
            shutil.copy2(bag, landing / bag.name)
            start = time.perf_counter()
            summary = ingest(str(root), overrides=overrides)
            walls.append(time.perf_counter() - start)
            assert summary.ingested == [bag.name], summary.message
            read.append(len(reads))
        # the old way: every bag of the project perceived again (one fresh full ingest)
        reads.clear()
        full, _ = run(base[:n] + extra[:1], work, f"full{n}", overrides)
        rows.append((n, statistics.median(walls), max(read), full, len(reads)))
        print(f"N={n}: incremental runs {', '.join(f'{w:.2f}' for w in walls)} s")
    print(
        f"\nincremental ingest (one new {duration:g} s bag, sequential runner, median of "
        f"{repeat}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    )
    head = f"{'N':>3}{'bags read':>11}{'wall s':>9}{'full re-ingest s':>18}{'bags read':>11}"
    print(head)
    for n, wall, read_new, full, read_full in rows:
        print(f"{n:>3}{read_new:>11}{wall:>9.2f}{full:>18.2f}{read_full:>11}")
    small, large = rows[0], rows[-1]
    print(
        f"N={large[0]} vs N={small[0]}: incremental {large[1] / small[1]:.2f}x the time "
        f"(independent of N: ~1.0); full re-ingest {large[3] / small[3]:.2f}x"
    )
    assert all(r[2] == 1 for r in rows), "an incremental run read more than the new bag"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=["all", "incremental", "runners"], default="all")
    parser.add_argument("--bags", type=int, default=8)
    parser.add_argument("--duration", type=float, default=2.0, help="drive length (s)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 8], help="project sizes N")
    parser.add_argument("--repeat", type=int, default=3, help="new bags timed per N")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="prlp-bench-flows-"))
    if args.mode in ("all", "incremental"):
        try:
            incremental(work / "incremental", args.sizes, args.repeat, args.duration)
        finally:
            if args.mode == "incremental":
                shutil.rmtree(work, ignore_errors=True)
        if args.mode == "incremental":
            return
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
