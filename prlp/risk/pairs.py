"""The (origin, horizon) pairs of the end-to-end evaluation and the metrics pooled from them.

:func:`collect_pairs` adds one fold's predictions of one view to a :class:`ViewPairs` (true and
predicted levels of the model and its baselines, the current level, horizon, scene, fold, the
current state's own level and the lead times); :func:`pooled_metrics` turns the pairs of every
fold and repeat into the reviewer metrics of ``risk.json`` (:mod:`prlp.risk.evaluation`
describes them; the scores are :mod:`prlp.risk.scores`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from prlp.errors import InputError
from prlp.risk.naming import STATE_COLUMNS
from prlp.risk.scores import (
    RISKY,
    bootstrap_difference,
    bootstrap_rates,
    lead_summary,
    lead_times,
    score,
)

PREDICTORS = ("model", "cv", "persistence")
PLAIN_VOTE = "model_plain_vote"
"""The model's predicted states classified by the plain vote (no operating point)."""


@dataclass
class ViewPairs:
    """Pooled (origin, horizon) pairs of one view over every fold and repeat."""

    true: list[np.ndarray] = field(default_factory=list)
    current: list[np.ndarray] = field(default_factory=list)
    k: list[np.ndarray] = field(default_factory=list)
    group: list[np.ndarray] = field(default_factory=list)
    fold: list[np.ndarray] = field(default_factory=list)
    now_true: list[np.ndarray] = field(default_factory=list)
    now_pred: list[np.ndarray] = field(default_factory=list)
    preds: dict[str, list[np.ndarray]] = field(default_factory=dict)
    ttc: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    leads: dict[str, list[np.ndarray]] = field(default_factory=dict)
    timeline: pd.DataFrame | None = None
    timeline_changes: int = -1

    def add(self, name: str, store: dict[str, list[np.ndarray]], value: np.ndarray) -> None:
        """Append ``value`` to ``store[name]``."""
        store.setdefault(name, []).append(value)

    def merge(self, other: ViewPairs) -> None:
        """Append the pairs of a later fold (``other``), keeping the first best timeline."""
        for name in ("true", "current", "k", "group", "fold", "now_true", "now_pred", "ttc"):
            getattr(self, name).extend(getattr(other, name))
        for mine, theirs in ((self.preds, other.preds), (self.leads, other.leads)):
            for name, values in theirs.items():
                mine.setdefault(name, []).extend(values)
        if other.timeline_changes > self.timeline_changes:
            self.timeline, self.timeline_changes = other.timeline, other.timeline_changes


def timeline_of(sp: Any, truth: np.ndarray) -> tuple[pd.DataFrame, int]:
    """Per-origin rows of the test track with the most true level changes (Fig. 13)."""
    table = sp.table
    ids = table["track_id"].to_numpy().astype(str)
    changes = (
        pd.Series(np.r_[False, (truth[1:] != truth[:-1]) & (ids[1:] == ids[:-1])])
        .groupby(ids)
        .sum()
    )
    track = str(changes.idxmax())
    rows = np.flatnonzero(ids[sp.origin] == track)
    origin = sp.origin[rows]
    out = pd.DataFrame(
        {
            "track_id": track,
            "frame": table["frame"].to_numpy()[origin],
            "t": table["t"].to_numpy()[origin],
            "x": table["x"].to_numpy()[origin],
            "y": table["y"].to_numpy()[origin],
            "level_true": truth[origin],
        }
    )
    for k in range(sp.levels.shape[1]):
        out[f"pred_x_{k + 1}"] = sp.states[rows, k, 0]
        out[f"pred_y_{k + 1}"] = sp.states[rows, k, 1]
        out[f"level_{k + 1}"] = sp.levels[rows, k]
        if sp.levels_ttc is not None:
            out[f"level_ttc_{k + 1}"] = sp.levels_ttc[rows, k]
    return out, int(changes.max())


def _current_states(sp: Any, view: str) -> np.ndarray:
    current = getattr(sp, "current", None)
    if current is not None:
        return np.asarray(current, dtype=float)
    from prlp.history import view_columns

    columns = list(view_columns(STATE_COLUMNS, view))
    return sp.table[columns].to_numpy(dtype=float)[sp.origin]


def collect_pairs(store: ViewPairs, sp: Any, sp_cv: Any, phi: Any, view: str, fold_no: int) -> None:
    """Add one fold's predictions of one view to ``store``.

    ``sp`` holds the model's, ``sp_cv`` constant velocity's predictions on the same test rows;
    ``phi`` classifies the current states (the persistence baseline and the ``now`` figures).
    """
    valid = sp.target >= 0
    row_levels = sp.table["_level"].to_numpy().astype(str)
    row_ttc = sp.table["_level_ttc"].to_numpy().astype(str)
    t_pred = sp.target.shape[1]
    shape = sp.target.shape
    store.true.append(row_levels[sp.target[valid]])
    store.current.append(np.broadcast_to(row_levels[sp.origin][:, None], shape)[valid])
    store.k.append(np.broadcast_to(np.arange(1, t_pred + 1)[None, :], shape)[valid])
    groups = sp.table["_group"].to_numpy().astype(str)
    store.group.append(np.broadcast_to(groups[sp.origin][:, None], shape)[valid])
    store.fold.append(np.full(int(valid.sum()), fold_no))
    now = phi.predict(_current_states(sp, view)).astype(str)
    store.now_true.append(row_levels[sp.origin])
    store.now_pred.append(now)
    persist = np.repeat(now[:, None], t_pred, axis=1)
    full = {"model": sp.levels, "cv": sp_cv.levels, "persistence": persist}
    for name, levels in full.items():
        store.add(name, store.preds, levels[valid].astype(str))
        store.add(name, store.leads, lead_times(sp.origin, sp.target, row_levels, levels))
    if getattr(phi, "operating_point", None) is not None and len(sp.states):
        # the same predicted states by the plain vote: what the operating point changed
        plain = phi.predict(sp.states[valid].reshape(-1, sp.states.shape[-1]), biased=False)
        store.add(PLAIN_VOTE, store.preds, plain.astype(str))
    if sp.levels_ttc is not None:
        store.ttc.append(
            (
                row_ttc[sp.target[valid]],
                np.broadcast_to(row_ttc[sp.origin][:, None], shape)[valid],
                sp.levels_ttc[valid].astype(str),
            )
        )
    timeline, changes = timeline_of(sp, row_levels)
    if changes > store.timeline_changes:
        store.timeline, store.timeline_changes = timeline, changes


def pooled_metrics(store: ViewPairs, n_boot: int, seed: int, fps: float) -> dict[str, Any]:
    """The reviewer metrics of ``risk.json`` from the pooled pairs of one view.

    Raises:
        InputError: No test state had enough history for a prediction.
    """
    from prlp.protocol import fold_summary

    if not store.true:
        raise InputError("no test state had enough history for a prediction")
    true, current = np.concatenate(store.true), np.concatenate(store.current)
    ks, groups = np.concatenate(store.k), np.concatenate(store.group)
    folds = np.concatenate(store.fold)
    pred = {name: np.concatenate(v) for name, v in store.preds.items()}
    metrics = score(true, pred["model"], current)
    metrics["baselines"] = {
        name: score(true, pred[name], current) for name in ("cv", "persistence")
    }
    metrics["per_horizon"] = {
        str(k): float(np.mean(true[ks == k] == pred["model"][ks == k])) for k in np.unique(ks)
    }
    metrics["error_per_horizon"] = {
        name: {
            str(k): {
                level: rate
                for level, rate in score(true[ks == k], pred[name][ks == k], current[ks == k])[
                    "error"
                ].items()
                if level in RISKY
            }
            for k in np.unique(ks)
        }
        for name in PREDICTORS
    }
    if len(store.preds.get(PLAIN_VOTE, [])) == len(store.true):  # every fold had an operating point
        plain = score(true, np.concatenate(store.preds[PLAIN_VOTE]), current)
        metrics["plain_vote"] = {
            key: plain[key]
            for key in (
                "accuracy",
                "error",
                "false_warning",
                "missed_warning",
                "dangerous_precision",
            )
        }
        metrics["plain_vote"]["meaning"] = (
            "the model's predicted states classified by the plain one-vs-one vote (no warning "
            "operating point): what the operating point changed"
        )
    now_true, now_pred = np.concatenate(store.now_true), np.concatenate(store.now_pred)
    now = score(now_true, now_pred, now_true)
    metrics["now"] = {
        "accuracy": now["accuracy"],
        "error": now["error"],
        "n": now["n"],
        "meaning": "the current observed state classified, no prediction (horizon 0): how much "
        "of the miss rate the state estimate alone costs",
    }
    # per-scene counts → bootstrap intervals over scenes
    unique, g_idx = np.unique(groups, return_inverse=True)
    change = true != current

    def counts(mask: np.ndarray, hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.bincount(g_idx[mask], weights=hit[mask], minlength=len(unique)),
            np.bincount(g_idx[mask], minlength=len(unique)).astype(float),
        )

    ci: dict[str, Any] = {name: {"accuracy": {}, "change_accuracy": {}} for name in PREDICTORS}
    diff: dict[str, Any] = {}
    everything = np.ones(len(true), dtype=bool)
    for name in PREDICTORS:
        hit = (pred[name] == true).astype(float)
        value, interval = bootstrap_rates(*counts(everything, hit), n_boot, seed)
        ci[name]["accuracy"] = {"value": value, "ci": interval}
        for k in np.unique(ks):
            mask = change & (ks == k)
            value, interval = bootstrap_rates(*counts(mask, hit), n_boot, seed + int(k))
            ci[name]["change_accuracy"][str(k)] = {
                "value": value, "ci": interval, "n": int(mask.sum())
            }  # fmt: skip
    hit_m = (pred["model"] == true).astype(float)
    for other in ("cv", "persistence"):
        hit_o = (pred[other] == true).astype(float)
        diff[other] = {}
        for k in np.unique(ks):
            mask = change & (ks == k)
            a, total = counts(mask, hit_m)
            b, _ = counts(mask, hit_o)
            value, interval = bootstrap_difference(a, b, total, n_boot, seed + int(k))
            diff[other][str(k)] = {"value": value, "ci": interval}
    metrics["change_accuracy_per_horizon"] = {
        name: ci[name]["change_accuracy"] for name in PREDICTORS
    }
    metrics["change_accuracy_difference"] = {
        f"model_minus_{other}": diff[other] for other in ("cv", "persistence")
    }
    metrics["accuracy_ci"] = {name: ci[name]["accuracy"] for name in PREDICTORS}
    metrics["lead_time"] = {
        name: lead_summary(np.concatenate(store.leads[name]), fps) for name in PREDICTORS
    }
    per_fold: dict[str, Any] = {}
    for name in PREDICTORS:
        scores = [score(true[folds == f], pred[name][folds == f], current[folds == f])
                  for f in np.unique(folds)]  # fmt: skip
        per_fold[name] = {
            "accuracy": fold_summary(s["accuracy"] for s in scores),
            "balanced_accuracy": fold_summary(s["balanced_accuracy"] for s in scores),
            "change_accuracy": fold_summary(s["change_accuracy"] for s in scores),
            **{
                f"error_{level}": fold_summary(s["error"].get(level) for s in scores)
                for level in RISKY
            },
        }
    metrics["folds"] = per_fold
    if store.ttc:
        t_true = np.concatenate([t[0] for t in store.ttc])
        t_cur = np.concatenate([t[1] for t in store.ttc])
        t_pred = np.concatenate([t[2] for t in store.ttc])
        metrics["ttc_only"] = score(t_true, t_pred, t_cur)
        metrics["ttc_only"]["truth"] = "its own TTC-only clustering's labels"
    return metrics
