"""The online step a vehicle runs per frame, for 20 pedestrians on one core.

Per frame (6.5 fps, a 154 ms budget): the new raw observations of every pedestrian go into the
past-only filter (:class:`prlp.features.causal.OnlineCausalFilter`), the filtered positions
extend each pedestrian's history, and the composed predictor runs on the 20 histories
(:meth:`prlp.predictor.RiskPredictor.predict_arrays`: trajectory model → predicted ``x, y, vx,
vy, ttc`` → Φ_all SVM with Platt probabilities → the level sequence of the next ``t_pred``
frames). The same code serves the pyfunc model; the step's outputs are checked against the batch
path (:meth:`RiskPredictor.predict` on the features table of the same raw samples) before timing,
and the baseline's levels and probabilities against the served path's.

Reported: p50 / p99 / max of the whole step, as this thread's CPU time (the target: one core)
and as wall time (includes waiting for a busy CPU: on a shared machine its tail is the
scheduler's), and the filter / model stages, for the LSTM and the constant-velocity trajectory
model × the cubic and Gaussian Φ_all, beside the 154 ms frame budget (target p99 ≤ 2 ms). The
**baseline**, measured in the same run, is the path before the numpy evaluators
(:mod:`prlp.risk.fast_svm`): scikit-learn's ``SVC.decision_function``, once for the levels and
once more for the probabilities. The load average is printed before and after.

Run: ``.venv/bin/python benchmarks/bench_online.py [--frames 2000] [--peds 20] [--interleave]``
(``--interleave``: the configurations take turns frame by frame, each step starting with caches
another one used, see :func:`run`).
"""

from __future__ import annotations

import argparse
import os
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
from prlp.risk.classifier import LevelClassifier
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
        out[f"lstm+{kernel} [baseline]"] = RiskPredictor(lstm, SklearnSVC(phi))
    return out


class SklearnSVC(LevelClassifier):
    """Baseline Φ_all: sklearn's ``SVC`` decisions, one pass for levels, one for probabilities.

    The classifier path before :mod:`prlp.risk.fast_svm` (for the Gaussian kernel; the cubic one
    had the closed form already, evaluated twice).
    """

    def __init__(self, clf: LevelClassifier) -> None:
        super().__init__(clf.pipeline, clf.kernel, clf.features, clf.prob_a, clf.prob_b, clf.mirror)
        self.evaluator_ = self.fast_ = None  # decision_function falls back to the SVC

    def predict_with_proba(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: N803
        """Levels and probabilities from two sklearn decision passes."""
        return self.predict(X), super().predict_with_proba(X)[1]


class OnlineStep:
    """Per-frame state of the vehicle: the causal filter and the feature-rate histories.

    The histories of all pedestrians live in one array (slot, the newest ``max_obs + 1``
    filtered positions, oldest first), shifted by one vectorised copy per frame, so building
    the 20 histories of a frame is slicing, not 20 array constructions.
    """

    def __init__(self, predictor: RiskPredictor, window_s: float, ttc_cap_s: float) -> None:
        self.predictor = predictor
        self.window_s = window_s
        self.ttc_cap_s = ttc_cap_s
        self.reset()
        self.stages: dict[str, list[float]] = {
            "filter": [], "model": [], "total": [], "filter_cpu": [], "model_cpu": [], "cpu": []
        }  # fmt: skip

    def reset(self) -> None:
        """Forget every pedestrian (a new scene)."""
        self.filter = OnlineCausalFilter(self.window_s)
        self.slot: dict[str, int] = {}
        self.keep = self.predictor.max_obs + 1
        self.buf = np.zeros((64, self.keep, 2))
        self.length = np.zeros(64, dtype=np.int64)

    def _slot(self, ped: str) -> int:
        slot = self.slot.get(ped)
        if slot is None:
            slot = self.slot[ped] = len(self.slot)
            if slot == len(self.length):
                self.buf = np.concatenate([self.buf, np.zeros_like(self.buf)])
                self.length = np.concatenate([self.length, np.zeros_like(self.length)])
        return slot

    def __call__(
        self, g: float, new: list[tuple[str, float, float, float]]
    ) -> tuple[list[str], np.ndarray, np.ndarray]:
        start, cpu = time.perf_counter(), time.thread_time()
        for ped, t, x, y in new:
            self.filter.update(ped, t, x, y)
        peds = sorted({p for p, *_ in new} | set(self.slot))
        pos = self.filter.estimate(peds, g)
        slots = np.array([self._slot(p) for p in peds], dtype=np.int64)
        self.buf[slots, :-1] = self.buf[slots, 1:]
        self.buf[slots, -1] = pos
        self.length[slots] = np.minimum(self.length[slots] + 1, self.keep)
        lengths = self.length[slots].tolist()
        min_obs, max_obs = self.predictor.min_obs, self.predictor.max_obs
        take = [i for i, n in enumerate(lengths) if n >= min_obs]
        ready = [peds[i] for i in take]
        mid, mid_cpu = time.perf_counter(), time.thread_time()
        if not ready:
            return ready, np.zeros((0, 5, 5)), np.zeros((0, 5), dtype=object)
        hist = [self.buf[slots[i], self.keep - min(lengths[i], max_obs) :] for i in take]
        last = self.buf[slots[take], -1]
        states, levels, _proba, _ = self.predictor.predict_arrays(hist, last)
        end, end_cpu = time.perf_counter(), time.thread_time()
        self.stages["filter"].append(mid - start)
        self.stages["model"].append(end - mid)
        self.stages["total"].append(end - start)
        self.stages["filter_cpu"].append(mid_cpu - cpu)
        self.stages["model_cpu"].append(end_cpu - mid_cpu)
        self.stages["cpu"].append(end_cpu - cpu)
        return ready, states, levels


def run(
    predictors: dict[str, RiskPredictor], raw: pd.DataFrame, frames: int, params: FeatureParams
) -> dict[str, OnlineStep]:
    """Feed ``raw`` frame by frame (looping the scene with fresh ids) to every predictor.

    With several predictors they run interleaved, frame by frame (each frame goes to every
    predictor in turn): a change of the machine's load hits all of them alike, and each step
    starts with caches another configuration has used (closer to a vehicle, which runs
    perception between two frames, and slower than one configuration run alone).
    """
    steps = {
        name: OnlineStep(p, params.causal_window_s, params.ttc_cap_s)
        for name, p in predictors.items()
    }
    per_scene = int((raw["t"].max()) * FPS)
    rows = raw.sort_values("t")
    t_all, ids = rows["t"].to_numpy(), rows["track_id"].to_numpy()
    xy = rows[["x", "y"]].to_numpy()
    done = 0
    rep = 0
    while done < frames:
        for step in steps.values():
            step.reset()
        fed = 0
        for k in range(per_scene):
            g = k / FPS
            new = []
            while fed < len(t_all) and t_all[fed] <= g + 1e-9:
                new.append((f"{ids[fed]}-{rep}", t_all[fed], xy[fed, 0], xy[fed, 1]))
                fed += 1
            for step in steps.values():
                step(g, new)
            done += 1
            if done >= frames:
                break
        rep += 1
    return steps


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
    """p50, p99 and max of durations (s) in ms."""
    ms = np.asarray(values) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max())


def check_baseline(base: RiskPredictor, served: RiskPredictor, raw: pd.DataFrame) -> float:
    """The baseline gives the served path's levels; returns the max |Δ probability|."""
    params = FeatureParams(interaction=InteractionRule(enabled=False))
    features = compute_features(raw, params)
    a, b = base.predict(features), served.predict(features)
    if not (a["level"].to_numpy() == b["level"].to_numpy()).all():
        raise AssertionError("baseline and served levels differ")
    cols = [c for c in a.columns if c.startswith("p_")]
    return float(np.abs(a[cols].to_numpy() - b[cols].to_numpy()).max())


def main() -> None:
    """Check the online step against the batch path, then time every configuration."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--peds", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kernels", nargs="+", default=["cubic", "gaussian"])
    parser.add_argument(
        "--interleave", action="store_true", help="run the configurations frame by frame"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    params = FeatureParams(interaction=InteractionRule(enabled=False))
    with threadpool_limits(limits=1):
        predictors = make_predictors(args.seed, tuple(args.kernels))
        raw = raw_scene(args.peds, seconds=12.0, seed=args.seed + 1)
        print(f"# Online step, {args.peds} pedestrians, one core, raw samples at {RAW_HZ:g} Hz")
        print(f"frame budget at {FPS} fps: {BUDGET_MS:.0f} ms; target p99 <= 2 ms")
        print("cpu = this thread's CPU time; wall = elapsed (includes waiting for a busy CPU)")
        print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}\n".format(*os.getloadavg()))
        for name, predictor in predictors.items():
            if name.endswith("[baseline]"):
                served = predictors[name.removesuffix(" [baseline]")]
                diff = check_baseline(predictor, served, raw)
                print(f"{name}: same levels as the served path, max |Δ p| {diff:.1e}")
                continue
            err, differ, compared = check_against_batch(predictor, raw, params)
            print(
                f"{name}: online vs batch RiskPredictor.predict: max |state diff| {err:.1e}, "
                f"{differ} of {compared} levels differ"
            )
        if args.interleave:
            run(predictors, raw, 200, params)  # warm-up
            steps = run(predictors, raw, args.frames, params)
        else:  # one configuration after the other (warm caches; the previous session's way)
            steps = {}
            for name, predictor in predictors.items():
                run({name: predictor}, raw, 200, params)  # warm-up
                steps.update(run({name: predictor}, raw, args.frames, params))
        order = "interleaved frame by frame" if args.interleave else "one after the other"
        print(f"\n## Whole step, {args.frames} frames, configurations run {order}")
        print(f"(ms; budget {BUDGET_MS:.0f} ms; ratios of the cpu p99)")
        print(
            f"{'model':26} {'cpu p50':>8} {'cpu p99':>8} {'cpu max':>8} {'wall p50':>9} "
            f"{'wall p99':>9} {'p99 cpu/budget':>15} {'p99 cpu/baseline':>17}"
        )
        for name, step in steps.items():
            c50, c99, ctop = pct(step.stages["cpu"])
            w50, w99, _ = pct(step.stages["total"])
            kernel = name.split("+")[1].split()[0]
            base = steps.get(f"lstm+{kernel} [baseline]")
            ratio = f"{c99 / pct(base.stages['cpu'])[1]:17.2f}" if base is not None else ""
            print(
                f"{name:26} {c50:8.3f} {c99:8.3f} {ctop:8.3f} {w50:9.3f} {w99:9.3f} "
                f"{c99 / BUDGET_MS:15.2%} {ratio}"
            )
        print("\n## Stages (cpu ms: p50 / p99)")
        cols = ("filter p50", "filter p99", "model p50", "model p99")
        print(f"{'model':26} " + " ".join(f"{c:>10}" for c in cols))
        for name, step in steps.items():
            f50, f99, _ = pct(step.stages["filter_cpu"])
            m50, m99, _ = pct(step.stages["model_cpu"])
            print(f"{name:26} {f50:10.3f} {f99:10.3f} {m50:10.3f} {m99:10.3f}")
        print("\nload average (1, 5, 15 min) after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
