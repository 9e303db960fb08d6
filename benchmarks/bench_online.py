"""The online step a vehicle runs per frame, for 20 pedestrians on one core.

Per frame (6.5 fps, a 154 ms budget): the new raw observations of every pedestrian go into the
past-only filter (:class:`prlp.features.causal.OnlineCausalFilter`), the filtered positions
extend each pedestrian's history, and the composed predictor runs on the 20 histories
(:meth:`prlp.predictor.RiskPredictor.predict_arrays`: trajectory model → predicted ``x, y, vx,
vy, ttc`` → Φ_all SVM with Platt probabilities → the level sequence of the next ``t_pred``
frames). The same code serves the pyfunc model; the step's outputs are checked against the batch
path (:meth:`RiskPredictor.predict` on the features table of the same raw samples) before timing.

Reported: p50 / p99 / max of the whole step and of its stages, for the LSTM and the
constant-velocity trajectory model, beside the 154 ms frame budget (target p99 ≤ 2 ms).

Run: ``.venv/bin/python benchmarks/bench_online.py [--frames 2000] [--peds 20]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
import torch
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.config import FeatureParams, InteractionRule, TrajectoryParams
from prlp.features import compute_features
from prlp.features.causal import OnlineCausalFilter
from prlp.predictor import STATE, RiskPredictor
from prlp.risk.synthetic import crossing_features
from prlp.risk.training import fit_classifier
from prlp.trajectory import ConstantVelocityPredictor, fit_lstm

FPS = 6.5
BUDGET_MS = 1000.0 / FPS
RAW_HZ = 10.0  # LiDAR / KITTI rate: one or two raw samples per feature frame


def raw_scene(peds: int, seconds: float, seed: int) -> pd.DataFrame:
    """Raw tracks (``prlp.schema.TRACKS``) of pedestrians crossing ahead, with sensor noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1 / RAW_HZ)
    parts = []
    for p in range(peds):
        ego = rng.uniform(0.0, 8.0)
        x0, y0 = rng.uniform(8, 35), rng.choice([-1, 1]) * rng.uniform(1, 10)
        walk = -np.sign(y0) * rng.uniform(0.5, 1.8)
        x = x0 - ego * t + rng.normal(0, 0.08, len(t))
        y = y0 + walk * t + rng.normal(0, 0.08, len(t))
        parts.append(
            pd.DataFrame(
                {
                    "dataset": "bench",
                    "scene": "online",
                    "track_id": f"p{p:02d}",
                    "frame": np.arange(len(t)),
                    "t": t,
                    "x": x,
                    "y": y,
                    "ego_speed": ego,
                    "ego_yaw_rate": 0.0,
                    "source": "bench",
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def make_predictors(seed: int, kernels: tuple[str, ...]) -> dict[str, RiskPredictor]:
    """LSTM (default size) and CV trajectory models × Φ_all kernels (Platt probabilities)."""
    train = crossing_features(300, frames=30, seed=seed)
    states = train[list(STATE)].to_numpy()
    dist = np.hypot(states[:, 0], states[:, 1])
    levels = np.asarray(LEVELS, dtype=object)[
        np.searchsorted(np.quantile(dist, [0.25, 0.5, 0.75]), dist)
    ]
    from prlp.config import ClassifierParams

    lstm = fit_lstm(train, TrajectoryParams(epochs=2, min_steps=0), seed)
    cv = ConstantVelocityPredictor(t_pred=5, fps=FPS)
    out = {}
    for kernel in kernels:
        phi = fit_classifier(
            states, levels, kernel, ClassifierParams(max_train_states=3000), seed, STATE,
            platt=True,
        )  # fmt: skip
        out[f"lstm+{kernel}"] = RiskPredictor(lstm, phi)
        out[f"cv+{kernel}"] = RiskPredictor(cv, phi)
    return out


class OnlineStep:
    """Per-frame state of the vehicle: the causal filter and the feature-rate histories."""

    def __init__(self, predictor: RiskPredictor, window_s: float, ttc_cap_s: float) -> None:
        self.predictor = predictor
        self.filter = OnlineCausalFilter(window_s)
        self.ttc_cap_s = ttc_cap_s
        self.history: dict[str, list[np.ndarray]] = {}
        self.stages: dict[str, list[float]] = {"filter": [], "model": [], "total": [], "cpu": []}

    def __call__(
        self, g: float, new: list[tuple[str, float, float, float]]
    ) -> tuple[list[str], np.ndarray, np.ndarray]:
        start, cpu = time.perf_counter(), time.thread_time()
        for ped, t, x, y in new:
            self.filter.update(ped, t, x, y)
        peds = sorted({p for p, *_ in new} | set(self.history))
        pos = self.filter.estimate(peds, g)
        for ped, xy in zip(peds, pos, strict=True):
            self.history.setdefault(ped, []).append(xy)
            del self.history[ped][: -self.predictor.max_obs - 1]
        ready = [p for p in peds if len(self.history[p]) >= self.predictor.min_obs]
        mid = time.perf_counter()
        if not ready:
            return ready, np.zeros((0, 5, 5)), np.zeros((0, 5), dtype=object)
        hist = [np.asarray(self.history[p][-self.predictor.max_obs :]) for p in ready]
        last = np.array([h[-1] for h in hist])
        states, levels, _proba, _ = self.predictor.predict_arrays(hist, last)
        end = time.perf_counter()
        self.stages["filter"].append(mid - start)
        self.stages["model"].append(end - mid)
        self.stages["total"].append(end - start)
        self.stages["cpu"].append(time.thread_time() - cpu)
        return ready, states, levels


def run(
    predictor: RiskPredictor, raw: pd.DataFrame, frames: int, params: FeatureParams
) -> OnlineStep:
    """Feed ``raw`` frame by frame (looping the scene with fresh ids) and time every step."""
    step = OnlineStep(predictor, params.causal_window_s, params.ttc_cap_s)
    per_scene = int((raw["t"].max()) * FPS)
    rows = raw.sort_values("t")
    t_all, ids = rows["t"].to_numpy(), rows["track_id"].to_numpy()
    xy = rows[["x", "y"]].to_numpy()
    done = 0
    rep = 0
    while done < frames:
        step.filter = OnlineCausalFilter(params.causal_window_s)
        step.history = {}
        fed = 0
        for k in range(per_scene):
            g = k / FPS
            new = []
            while fed < len(t_all) and t_all[fed] <= g + 1e-9:
                new.append((f"{ids[fed]}-{rep}", t_all[fed], xy[fed, 0], xy[fed, 1]))
                fed += 1
            step(g, new)
            done += 1
            if done >= frames:
                break
        rep += 1
    return step


def check_against_batch(
    predictor: RiskPredictor, raw: pd.DataFrame, params: FeatureParams
) -> tuple[float, int, int]:
    """Online step vs ``RiskPredictor.predict`` on the features table of the same raw samples.

    Returns:
        Max |online − batch| of the predicted states, the number of predicted levels that
        differ and the number compared.
    """
    features = compute_features(raw, params)
    batch = predictor.predict(features).set_index(["track_id", "frame", "k"])
    step = OnlineStep(predictor, params.causal_window_s, params.ttc_cap_s)
    rows = raw.sort_values("t")
    t_all, ids, xy = rows["t"].to_numpy(), rows["track_id"].to_numpy(), rows[["x", "y"]].to_numpy()
    fed, worst, differ, compared = 0, 0.0, 0, 0
    for k in range(int(features["frame"].max()) + 1):
        g = k / FPS
        new = []
        while fed < len(t_all) and t_all[fed] <= g + 1e-9:
            new.append((ids[fed], t_all[fed], xy[fed, 0], xy[fed, 1]))
            fed += 1
        ready, states, levels = step(g, new)
        for i, ped in enumerate(ready):
            ref = batch.loc[[(ped, k, h) for h in range(1, states.shape[1] + 1)]]
            worst = max(worst, float(np.abs(ref[list(STATE)].to_numpy(float) - states[i]).max()))
            differ += int((ref["level"].to_numpy() != levels[i]).sum())
            compared += len(ref)
    if compared != len(batch):
        raise AssertionError(f"online step predicted {compared} states, batch {len(batch)}")
    return worst, differ, compared


def pct(values: list[float]) -> tuple[float, float, float]:
    ms = np.asarray(values) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--peds", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kernels", nargs="+", default=["cubic", "gaussian"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    params = FeatureParams(interaction=InteractionRule(enabled=False))
    with threadpool_limits(limits=1):
        predictors = make_predictors(args.seed, tuple(args.kernels))
        raw = raw_scene(args.peds, seconds=12.0, seed=args.seed + 1)
        print(f"# Online step, {args.peds} pedestrians, one core, raw samples at {RAW_HZ:g} Hz")
        print(f"frame budget at {FPS} fps: {BUDGET_MS:.0f} ms; target p99 <= 2 ms")
        print("wall = elapsed (includes waiting for a busy CPU); cpu = this thread's CPU time\n")
        for name, predictor in predictors.items():
            err, differ, compared = check_against_batch(predictor, raw, params)
            print(
                f"{name}: online vs batch RiskPredictor.predict: max |state diff| {err:.1e}, "
                f"{differ} of {compared} levels differ"
            )
        head = f"{'model':14} {'stage':10} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"
        print(f"\n{head} {'p99/budget':>11}")
        for name, predictor in predictors.items():
            run(predictor, raw, 200, params)  # warm-up
            step = run(predictor, raw, args.frames, params)
            for stage in ("filter", "model", "total", "cpu"):
                p50, p99, top = pct(step.stages[stage])
                label = {"total": "total wall", "cpu": "total cpu"}.get(stage, stage)
                print(
                    f"{name:14} {label:10} {p50:8.3f} {p99:8.3f} {top:8.3f} {p99 / BUDGET_MS:11.2%}"
                )


if __name__ == "__main__":
    main()
