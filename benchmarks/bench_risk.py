"""Risk module benchmarks: 1M-state clustering (time, peak memory, agreement with the exact
method) and SVM prediction speed of the closed-form evaluator against sklearn's SVC.

Run: ``.venv/bin/python benchmarks/bench_risk.py [--states 1000000]`` (a few minutes on 2 cores).
Everything runs with one BLAS/OpenMP thread (on a busy machine spinning threads are slow).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
from sklearn.metrics import adjusted_rand_score
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.risk.classifier import LevelClassifier, make_svm, prediction_speed
from prlp.risk.clustering import RiskClusterer
from prlp.risk.naming import STATE_COLUMNS, name_levels
from prlp.risk.synthetic import crossing_features


def states(n: int, seed: int) -> np.ndarray:
    frames = 30
    df = crossing_features(n_tracks=-(-n // frames), frames=frames, seed=seed)
    return df[list(STATE_COLUMNS)].to_numpy()[:n]


def timed_fit(est: RiskClusterer, x: np.ndarray) -> tuple[float, float, float]:
    """Wall seconds, CPU seconds (this process) and peak traced memory (GiB) of a fit."""
    tracemalloc.start()
    start, cpu = time.perf_counter(), time.process_time()
    est.fit(x)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    peak = tracemalloc.get_traced_memory()[1] / 2**30
    tracemalloc.stop()
    return seconds, cpu, peak


def bench_clustering(n: int) -> None:
    print(f"\n## Clustering {n:,} states (K=4), approximate methods")
    print("(wall time depends on machine load; CPU time is this process's own)")
    print(f"{'method':10} {'wall s':>8} {'CPU s':>8} {'peak GiB':>9} {'states/CPU-s':>13}")
    x = states(n, 0)
    for method in ("kpca_kmc", "sc"):
        est = RiskClusterer(4, method=method, random_state=0)
        sec, cpu, peak = timed_fit(est, x)
        print(f"{method:10} {sec:8.1f} {cpu:8.1f} {peak:9.2f} {n / cpu:13,.0f}")
    print("\n## Agreement with the exact method (adjusted Rand index), 4,000 states")
    small = states(4000, 1)
    print(f"{'method':10} {'ARI':>6} {'exact s':>8} {'approx s':>9}")
    for method in ("kpca_kmc", "sc"):
        t0 = time.perf_counter()
        exact = RiskClusterer(4, method=method, exact_max_states=4000, random_state=0).fit(small)
        t1 = time.perf_counter()
        approx = RiskClusterer(4, method=method, exact_max_states=1000, random_state=0).fit(small)
        t2 = time.perf_counter()
        ari = adjusted_rand_score(exact.labels_, approx.labels_)
        print(f"{method:10} {ari:6.3f} {t1 - t0:8.1f} {t2 - t1:9.1f}")


def bench_classifier(rows: int) -> None:
    print(f"\n## SVM prediction speed, {rows:,} rows, one core (obs/s)")
    x = states(20000, 2)
    labels = RiskClusterer(4, random_state=0).fit(x[:4000])
    names = np.asarray(name_levels(labels.centroids_))
    y = names[labels.predict(x)]
    assert set(y) <= set(LEVELS)
    print(f"{'kernel':10} {'closed form':>12} {'sklearn SVC':>12} {'ratio':>7} {'n_SV':>6}")
    for kernel in ("linear", "quadratic", "cubic", "gaussian"):
        pipe = make_svm(kernel, 10.0, 5, 0).fit(x[:5000], y[:5000])
        clf = LevelClassifier(pipe, kernel, STATE_COLUMNS)
        sk_rows = rows if kernel != "gaussian" else rows // 10
        sk = prediction_speed(pipe.predict, x, sk_rows, 0, repeats=1)
        fast = prediction_speed(clf.predict, x, rows, 0) if clf.fast_ is not None else float("nan")
        assert clf.fast_ is None or np.array_equal(clf.predict(x[:20000]), pipe.predict(x[:20000]))
        n_sv = pipe.named_steps["svc"].support_.size
        print(f"{kernel:10} {fast:12,.0f} {sk:12,.0f} {fast / sk:7.1f} {n_sv:6d}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=1_000_000)
    parser.add_argument("--rows", type=int, default=100_000)
    args = parser.parse_args()
    with threadpool_limits(limits=1):
        bench_classifier(args.rows)
        bench_clustering(args.states)


if __name__ == "__main__":
    main()
