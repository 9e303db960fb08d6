"""Trajectory benchmarks: the full cross-validated ADE study per dataset, and inference latency.

Run: ``.venv/bin/python benchmarks/bench_trajectory.py [--datasets kitti vci-dut] [--no-study]
[--per-horizon] [--transfer] [--no-latency] [--variants]``. Reads
``data/processed/<ds>.features.parquet`` (or ``<ds>/features.parquet``) and ``params.yaml``.

1. Study: ``evaluate_study`` (the one protocol: folds grouped by scene × repeats, T_pred = 1..8,
   LSTM and constant velocity on the same windows, runtime and paper views) per dataset: wall
   and CPU time, ADE/FDE tables of the runtime view with the LSTM/CV ratio, the paper view and
   the paper's Fig. 7 values, and the served model. ``--per-horizon`` also times the paper's
   protocol (one network per T_pred) against the default (one T=8 network per fold, sliced).
4. Variants (``--variants``): the runtime view at ``t_pred`` only (scene folds, 1 repeat) for
   each trajectory-model variant of issue 14 (ego inputs, ego-compensated frame, mirroring,
   held-out early stopping, ensembles): pooled ADE, per-fold LSTM/CV ratio mean ± std, CPU s.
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
    pview = result.get("views", {}).get("paper", {})
    print(" T | ADE lstm | ADE cv | lstm/cv | FDE lstm | FDE cv | paper view lstm/cv | Fig. 7")
    for i, t in enumerate(horizons):
        a_l, a_c = result["ade"]["lstm"][i], result["ade"]["cv"][i]
        f_l, f_c = result["fde"]["lstm"][i], result["fde"]["cv"][i]
        pv = paper[t - 1] if t <= len(paper) else float("nan")
        cells = f"{a_l:8.4f} | {a_c:6.4f} | {a_l / a_c:7.3f} | {f_l:8.4f} | {f_c:6.4f}"
        pcell = f"{pview['ade']['lstm'][i]:.4f}/{pview['ade']['cv'][i]:.4f}" if pview else "-"
        print(f"{t:2d} | {cells} | {pcell} | {pv:.4f}")
    ratio = result.get("ratio_at_t_pred") or {}
    if ratio.get("mean") is not None:
        print(
            f"per-fold LSTM/CV at T={result['t_pred']}: {ratio['mean']:.3f} ± {ratio['std']:.3f}"
            f" (min {ratio['min']:.3f}, max {ratio['max']:.3f}); served: {result['served']}"
        )
    return result


VARIANTS: dict[str, dict] = {
    "paper-like (vehicle frame, positions)": {"validation_share": 0.0},
    "+ ego speed/yaw inputs": {"validation_share": 0.0, "extra_inputs": True},
    "ego-compensated frame": {"validation_share": 0.0, "frame": "ego"},
    "held-out early stopping": {"validation_share": 0.2},
    "+ frame auto": {"validation_share": 0.2, "frame": "auto"},
    "+ mirroring": {"validation_share": 0.2, "frame": "auto", "mirror": True},
    "+ ensemble of 3": {"validation_share": 0.2, "frame": "auto", "mirror": True, "ensemble": 3},
}


def variants(name: str, features: pd.DataFrame, params, seed: int) -> None:
    """Runtime-view ADE at t_pred of each variant (scene folds, one repeat, same windows)."""
    from prlp.trajectory.study import study_view

    print(f"\n{name}: variants, runtime view, ADE at T={params.t_pred}, scene folds x 1")
    print(" variant | ADE lstm | ADE cv | pooled lstm/cv | per-fold lstm/cv | CPU s")
    for label, update in VARIANTS.items():
        p = params.model_copy(update={"t_pred_study": [params.t_pred], "repeats": 1} | update)
        cpu = time.process_time()
        r = study_view(features, p, seed, "runtime")
        ratio = r["ratio_at_t_pred"]
        a, b = r["ade"]["lstm"][0], r["ade"]["cv"][0]
        print(
            f" {label} | {a:.4f} | {b:.4f} | {a / b:.3f} | {ratio['mean']:.3f} ± "
            f"{ratio['std']:.3f} | {time.process_time() - cpu:.0f}"
        )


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
    parser.add_argument("--variants", action="store_true", help="Trajectory-model variants.")
    args = parser.parse_args()
    all_params = load_params(args.params)
    params, seed = all_params.trajectory, all_params.seed
    print(
        f"params: hidden {params.hidden_size}, epochs {params.epochs}, batch {params.batch_size}, "
        f"target {params.target}, extra_inputs {params.extra_inputs}, ensemble {params.ensemble}, "
        f"frame {params.frame}, mirror {params.mirror}, validation {params.validation_share}, "
        f"group_by {params.group_by}, repeats {params.repeats}, threads {params.threads}"
    )
    tables = {}
    for name in args.datasets:
        path = args.features_dir / f"{name}.features.parquet"
        if not path.exists():
            path = args.features_dir / name / "features.parquet"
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
        if args.variants:
            variants(name, tables[name], params, seed)
    if args.transfer and len(tables) > 1:
        transfer(tables, params, seed)
    if tables and not args.no_latency:
        name = "vci-dut" if "vci-dut" in tables else next(iter(tables))
        print(f"\nlatency model: trained on {name}")
        latency(tables[name], params, seed)


if __name__ == "__main__":
    main()
