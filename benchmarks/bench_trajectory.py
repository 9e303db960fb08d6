"""Trajectory benchmarks: the full cross-validated ADE study per dataset, and inference latency.

Run: ``.venv/bin/python benchmarks/bench_trajectory.py [--datasets kitti vci-dut] [--no-study]
[--per-horizon] [--transfer] [--no-latency]``. Reads ``data/processed/<ds>.features.parquet``
and ``params.yaml``.

1. Study: ``evaluate_study`` (5-fold CV grouped by track, T_pred = 1..8, LSTM and constant
   velocity on the same windows) per dataset: wall time, and ADE/FDE tables with the LSTM/CV
   ratio and the paper's Fig. 7 values. ``--per-horizon`` also times the paper's protocol (one
   network per T_pred) against the default (one T=8 network per fold, sliced).
2. Transfer (``--transfer``): train on one whole dataset, score on the others (generalisation to
   other recordings, no fold of the scored data seen).
3. Latency: ``predict`` on 1, 20 and 1000 pedestrians per call, one torch thread, median and p99
   over repeated calls, LSTM against the constant-velocity baseline in the same run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from prlp.config import load_params
from prlp.trajectory import ConstantVelocityPredictor, evaluate_study, fit_lstm
from prlp.trajectory.plots import PAPER_ADE
from prlp.trajectory.study import displacement_errors
from prlp.trajectory.training import feature_windows

ROOT = Path(__file__).resolve().parent.parent


def study(name: str, features: pd.DataFrame, params, seed: int) -> dict:
    wall, cpu = time.perf_counter(), time.process_time()
    result = evaluate_study(features, params, seed, name)
    result["seconds"] = time.perf_counter() - wall
    result["cpu_seconds"] = time.process_time() - cpu
    horizons = result["t_pred_study"]
    paper = PAPER_ADE.get(name, ("paper", [float("nan")] * 8))[1]
    print(
        f"\n{name}: {result['n_tracks']} tracks, {result['n_windows'][0]} windows (T=1), "
        f"{result['folds']}-fold x {result['repeats']}, mode {result['study_mode']}: "
        f"{result['seconds']:.1f} s wall, {result['cpu_seconds']:.1f} s CPU"
    )
    print(" T | ADE lstm | ADE cv | lstm/cv | FDE lstm | FDE cv | paper ADE")
    for i, t in enumerate(horizons):
        a_l, a_c = result["ade"]["lstm"][i], result["ade"]["cv"][i]
        f_l, f_c = result["fde"]["lstm"][i], result["fde"]["cv"][i]
        pv = paper[t - 1] if t <= len(paper) else float("nan")
        cells = f"{a_l:8.4f} | {a_c:6.4f} | {a_l / a_c:7.3f} | {f_l:8.4f} | {f_c:6.4f}"
        print(f"{t:2d} | {cells} | {pv:.4f}")
    return result


def transfer(tables: dict[str, pd.DataFrame], params, seed: int) -> None:
    """Train on all of one dataset, score on every window of each other one (T = t_pred)."""
    print(f"\ntransfer (train on one dataset, test on another), ADE at T_pred={params.t_pred} (m)")
    print(" train -> test | LSTM | CV | LSTM/CV")
    for src, train in tables.items():
        model = fit_lstm(train, params, seed)
        for dst, test in tables.items():
            if dst == src:
                continue
            w, fps, cols = feature_windows(test, params, model.t_pred)
            lstm = displacement_errors(model.predict_padded(w.history, w.lengths), w.future)[0]
            cv = ConstantVelocityPredictor(model.t_pred, fps, cols).predict(w.histories())
            base = displacement_errors(cv, w.future)[0]
            a, b = lstm.mean(), base.mean()
            print(f" {src} -> {dst} | {a:.4f} | {b:.4f} | {a / b:.3f}")


def latency(features: pd.DataFrame, params, seed: int) -> None:
    model = fit_lstm(features, params, seed)
    cv = ConstantVelocityPredictor(model.t_pred, model.fps, model.input_columns)
    windows, _, _ = feature_windows(features, params, model.t_pred)
    pool = windows.histories()
    rng = np.random.default_rng(0)
    torch.set_num_threads(1)
    print("\nlatency per predict() call, 1 thread (ms): median / p99")
    print("   n | LSTM median | LSTM p99 | CV median | CV p99 | LSTM/CV median")
    for n, reps in ((1, 300), (20, 300), (1000, 40)):
        batch = [pool[i] for i in rng.integers(0, len(pool), n)]
        times = {}
        for label, pred in (("lstm", model), ("cv", cv)):
            pred.predict(batch)  # warm-up
            ts = []
            for _ in range(reps):
                t0 = time.perf_counter()
                pred.predict(batch)
                ts.append((time.perf_counter() - t0) * 1000)
            times[label] = (np.median(ts), np.percentile(ts, 99))
        (lm, lp), (cm, cp) = times["lstm"], times["cv"]
        print(f"{n:4d} | {lm:11.3f} | {lp:8.3f} | {cm:9.4f} | {cp:6.4f} | {lm / cm:8.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="+", default=["kitti", "vci-dut"])
    parser.add_argument("--features-dir", type=Path, default=ROOT / "data" / "processed")
    parser.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    parser.add_argument("--no-study", action="store_true", help="Only measure latency.")
    parser.add_argument("--per-horizon", action="store_true", help="Also time per-T training.")
    parser.add_argument("--transfer", action="store_true", help="Cross-dataset generalisation.")
    parser.add_argument("--no-latency", action="store_true", help="Skip the latency table.")
    args = parser.parse_args()
    all_params = load_params(args.params)
    params, seed = all_params.trajectory, all_params.seed
    print(
        f"params: hidden {params.hidden_size}, epochs {params.epochs}, batch {params.batch_size}, "
        f"target {params.target}, extra_inputs {params.extra_inputs}, ensemble {params.ensemble}, "
        f"threads {params.threads}"
    )
    tables = {}
    for name in args.datasets:
        path = args.features_dir / f"{name}.features.parquet"
        if not path.exists():
            print(f"{name}: {path} missing, skipped")
            continue
        tables[name] = pd.read_parquet(path)
        if not args.no_study:
            fast = study(name, tables[name], params, seed)
            if args.per_horizon:
                slow = study(
                    name,
                    tables[name],
                    params.model_copy(update={"study_mode": "per_horizon"}),
                    seed,
                )
                print(
                    f"{name}: per-horizon / slice time = {slow['seconds'] / fast['seconds']:.1f}x"
                )
    if args.transfer and len(tables) > 1:
        transfer(tables, params, seed)
    if tables and not args.no_latency:
        name = "vci-dut" if "vci-dut" in tables else next(iter(tables))
        print(f"\nlatency model: trained on {name}")
        latency(tables[name], params, seed)


if __name__ == "__main__":
    main()
