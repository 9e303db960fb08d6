"""Risk module benchmarks: 1M-state clustering (time, peak memory, agreement with the exact
method), SVM prediction speed of the closed-form evaluator against sklearn's SVC, and the costs
of the evaluation protocol (stability bootstrap, repeated scene-grouped folds).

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
from prlp.risk.classifier import LevelClassifier, make_svm
from prlp.risk.clustering import RiskClusterer
from prlp.risk.kernel_study import prediction_speed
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


def bench_protocol(tracks: int) -> None:
    """Cost of the protocol's extras against their baseline in the same run.

    Stability bootstrap (10 scene resamples) against one clustering fit; the scene-grouped
    end-to-end evaluation (constant-velocity trajectories, both views) at 1 and 3 repeats.
    """
    from prlp.config import ClassifierParams, ClusteringParams, Params
    from prlp.protocol import scene_groups
    from prlp.risk.evaluation import evaluate_risk
    from prlp.risk.levels import discover_levels
    from prlp.risk.stability import stability

    print(f"\n## Protocol costs, {tracks} synthetic tracks x 20 frames (CPU s, this process)")
    features = crossing_features(n_tracks=tracks, frames=20, seed=4)
    params = ClusteringParams(k_min=4, k_max=4, method="kpca_kmc", stability_resamples=10)
    cpu = time.process_time()
    found = discover_levels(features, params.model_copy(update={"stability_resamples": 0}), 0)
    one_fit = time.process_time() - cpu
    states = features[list(STATE_COLUMNS)].to_numpy()
    cpu = time.process_time()
    stab = stability(
        states, scene_groups(features), found.labels["cluster"].to_numpy(), found.names["all"],
        params, 4, "kpca_kmc", 0,
    )  # fmt: skip
    print(f"discovery (sweep K=4, 4 feature sets) {one_fit:7.1f}")
    print(f"stability, 10 resamples               {time.process_time() - cpu:7.1f}  "
          f"(ARI {stab['ari']['mean']:.3f})")  # fmt: skip
    for repeats in (1, 3):
        p = Params(risk={"repeats": repeats, "clustering": params,
                         "classifier": ClassifierParams(kernels=["cubic"])})  # fmt: skip
        cpu = time.process_time()
        evaluate_risk(features, found.definition(), p, "cubic", None, "cv")
        print(
            f"evaluation, 5 folds x {repeats} repeat(s), 2 views {time.process_time() - cpu:7.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=1_000_000)
    parser.add_argument("--rows", type=int, default=100_000)
    parser.add_argument("--tracks", type=int, default=300, help="tracks of the protocol bench")
    args = parser.parse_args()
    with threadpool_limits(limits=1):
        bench_protocol(args.tracks)
        bench_classifier(args.rows)
        bench_clustering(args.states)


if __name__ == "__main__":
    main()
