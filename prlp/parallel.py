"""Run independent folds in worker processes, results in input order.

The cross-validation loops (the ADE study, the end-to-end evaluation) fit one model per fold;
the folds share nothing but their inputs, so on a machine with several cores they run in
parallel. Every fold seeds its own generators (torch, numpy, scikit-learn) from the fold's seed
and runs with one BLAS/torch thread, so a fold computes the same numbers in a worker as in the
parent: the caller combines the results in fold order and the metrics are byte-identical for
any number of workers (``tests/test_parallel.py`` checks it on the study and the evaluation).

Workers are *spawned* (fresh interpreters: no forked torch or OpenMP state) with one BLAS
thread each, once per process and number of workers: the study's two views and later calls
reuse them (a worker's start-up, importing torch, costs a few seconds). The number of
workers comes from the caller (the CLI's ``--jobs``, default
:func:`default_jobs`); it is an execution setting, not a parameter, because it never changes a
result.
"""

from __future__ import annotations

import atexit
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

JOBS_ENV = "PRLP_JOBS"
_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


CGROUP_ROOT = Path("/sys/fs/cgroup")


def cgroup_cpus(root: Path = CGROUP_ROOT) -> int | None:
    """CPUs a container's CPU quota allows (cgroup v2 ``cpu.max`` or v1 CFS quota), or None.

    A container limited to 2 CPUs on a 64-core host still sees all 64 in its affinity mask;
    its quota is what it may use.
    """
    try:
        quota, period = (root / "cpu.max").read_text().split()[:2]
    except (OSError, ValueError):
        try:
            quota = (root / "cpu" / "cpu.cfs_quota_us").read_text().strip()
            period = (root / "cpu" / "cpu.cfs_period_us").read_text().strip()
        except OSError:
            return None
    if quota in ("max", "-1") or not quota.isdigit() or not period.isdigit() or int(period) == 0:
        return None
    return max(1, math.ceil(int(quota) / int(period)))


def default_jobs() -> int:
    """Workers to use: ``$PRLP_JOBS`` if set, else the usable cores (at least 1).

    The usable cores are the process's CPU affinity, capped by a container's CPU quota
    (:func:`cgroup_cpus`).

    Raises:
        ValueError: ``$PRLP_JOBS`` is not a positive integer.
    """
    raw = os.environ.get(JOBS_ENV, "").strip()
    if raw:
        if not raw.isdigit() or int(raw) < 1:
            raise ValueError(f"{JOBS_ENV} must be a positive integer, got {raw!r}")
        return int(raw)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cores = os.cpu_count() or 1
    quota = cgroup_cpus()
    return max(1, min(cores, quota) if quota is not None else cores)


@contextmanager
def _one_thread_children() -> Iterator[None]:
    """Spawned children inherit one BLAS/OpenMP thread unless the caller chose otherwise."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    for name in _THREAD_VARS:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


_POOLS: dict[int, ProcessPoolExecutor] = {}
_WORKER_CPU_S = [0.0]


def worker_cpu_seconds() -> float:
    """CPU seconds spent in workers by :func:`map_folds` so far (add to ``process_time``)."""
    return _WORKER_CPU_S[0]


def _timed(work: Callable[..., T], *task: Any) -> tuple[T, float]:
    start = time.process_time()
    result = work(*task)
    return result, time.process_time() - start


def _pool(jobs: int) -> ProcessPoolExecutor:
    """The process's pool of ``jobs`` spawned workers (created on first use)."""
    if jobs not in _POOLS:
        with _one_thread_children():
            _POOLS[jobs] = ProcessPoolExecutor(jobs, multiprocessing.get_context("spawn"))
    return _POOLS[jobs]


@atexit.register
def shutdown_pools() -> None:
    """Stop every worker pool of this process (also run at exit)."""
    while _POOLS:
        _POOLS.popitem()[1].shutdown(wait=True, cancel_futures=True)


def map_folds(
    work: Callable[..., T],
    tasks: Sequence[tuple[Any, ...]],
    jobs: int = 1,
    done: Callable[[int], None] | None = None,
) -> list[T]:
    """``[work(*task) for task in tasks]``, in worker processes when ``jobs > 1``.

    With ``jobs > 1`` the workers are spawned: a script that calls this (directly or through
    ``evaluate_study``/``evaluate_risk``) needs Python's ``if __name__ == "__main__":`` guard.

    Args:
        work: A module-level function (it is pickled by reference into the workers).
        tasks: Argument tuples, one per fold; they are pickled to the workers.
        jobs: Worker processes (1 = run in this process, no pool).
        done: Called with the task's index as each result is taken, in input order.

    Returns:
        The results in the order of ``tasks``.

    Raises:
        Exception: The first failing task's own exception (the other tasks are cancelled).
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    if jobs == 1 or len(tasks) <= 1:
        out = []
        for i, task in enumerate(tasks):
            out.append(work(*task))
            if done:
                done(i)
        return out
    pool = _pool(jobs)
    futures: list[Future[tuple[T, float]]] = [pool.submit(_timed, work, *task) for task in tasks]
    results = []
    try:
        for i, future in enumerate(futures):
            result, cpu_s = future.result()
            results.append(result)
            _WORKER_CPU_S[0] += cpu_s
            if done:
                done(i)
    except BrokenProcessPool:
        _POOLS.pop(jobs, None)  # a worker died (killed, out of memory): start afresh next time
        raise
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    return results
