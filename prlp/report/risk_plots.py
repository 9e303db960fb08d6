"""Figures of the risk module (paper Figs. 8–14): PNG plus CSV/JSON data for ``dvc plots``.

* ``aic_bic.png`` / ``aic_bic.csv`` (Fig. 8): both AIC/BIC forms per method and K.
* ``silhouettes.png`` / ``silhouettes.csv`` (Fig. 9): per-point silhouettes, both methods.
* ``feature_sets.png`` (Fig. 10): S_p, S_v, S_TTC and S_all clusterings in the x–y plane.
* ``clusters.png`` (Figs. 11–12): levels in px–py–TTC and vx–vy–TTC.
* ``timeline.png`` / ``timeline.csv`` (Fig. 13): one track's predicted risk sequence.
* ``confusion.png`` / ``confusion.json`` (Fig. 14): confusion matrices of the model and baselines.
* ``change_accuracy.png`` / ``.csv``: level-change accuracy per horizon with bootstrap intervals
  over scenes, model and baselines, runtime and paper view.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from prlp import LEVELS
from prlp.io import atomic_path, write_json

if TYPE_CHECKING:
    from prlp.risk.levels import LevelDiscovery

COLORS = {
    "Independently Safe": "tab:blue",
    "Jointly Safe": "tab:red",
    "Dangerous": "gold",
    "Alert": "tab:purple",
}
"""Level colours (the paper's City-figure colours)."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)
    return path


def _csv(df: pd.DataFrame, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)
    return path


def plot_information_criteria(table: pd.DataFrame, out: Path) -> Path:
    """Fig. 8: AIC/BIC against K per method (likelihood form left, literal eqs. 15–16 right)."""
    plt = _plt()
    _csv(table, out.with_suffix(".csv"))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for method, group in table.groupby("method"):
        g = group.sort_values("k")
        for col, style in (("aic", "-o"), ("bic", "--s")):
            axes[0].plot(g.k, g[col], style, label=f"{method} {col.upper()}")
            axes[1].plot(g.k, g[f"{col}_paper"], style, label=f"{method} {col.upper()}")
    axes[0].set_title("AIC/BIC, Gaussian likelihood form")
    axes[1].set_title("AIC/BIC, eqs. 15–16 literally")
    for ax in axes:
        ax.set_xlabel("K")
        ax.legend(fontsize=7)
    return _save(fig, out)


def plot_silhouettes(per_point: dict[str, tuple[np.ndarray, np.ndarray]], out: Path) -> Path:
    """Fig. 9: silhouette values sorted within each cluster, one panel per method."""
    plt = _plt()
    rows = [
        pd.DataFrame({"method": m, "cluster": lab, "silhouette": val})
        for m, (val, lab) in per_point.items()
    ]
    _csv(pd.concat(rows, ignore_index=True), out.with_suffix(".csv"))
    fig, axes = plt.subplots(1, len(per_point), figsize=(5 * len(per_point), 4), squeeze=False)
    for ax, (method, (values, labels)) in zip(axes[0], per_point.items(), strict=True):
        y0 = 0
        for c in np.unique(labels):
            v = np.sort(values[labels == c])
            ax.fill_betweenx(np.arange(y0, y0 + len(v)), 0, v, alpha=0.7, label=f"cluster {c}")
            y0 += len(v) + 20
        if np.isnan(values).all():  # a collapsed partition (prlp.risk.clustering)
            ax.set_title(f"{method}: one cluster, no silhouette")
        else:
            ax.axvline(np.nanmean(values), color="k", ls="--", lw=1)
            ax.set_title(f"{method}: mean silhouette {np.nanmean(values):.2f}")
        ax.set_xlabel("silhouette")
        ax.set_yticks([])
        ax.legend(fontsize=7)
    return _save(fig, out)


def plot_feature_sets(features: pd.DataFrame, found: LevelDiscovery, out: Path) -> Path:
    """Fig. 10: clusterings of S_p, S_v, S_TTC and S_all, each shown in the x–y plane."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(16, 4), sharex=True, sharey=True)
    column = {"p": "cluster_p", "v": "cluster_v", "ttc": "cluster_ttc", "all": "cluster"}
    for ax, (key, title) in zip(
        axes,
        (("p", "location"), ("v", "velocity"), ("ttc", "TTC"), ("all", "all features")),
        strict=True,
    ):
        labels = found.labels[column[key]].to_numpy()
        names = np.asarray(found.names[key], dtype=object)[labels]
        for level in LEVELS:
            m = names == level
            ax.scatter(features.y[m], features.x[m], s=2, c=COLORS[level], label=level)
        ax.set_title(f"S_{key} ({title})")
        ax.set_xlabel("y (m, left +)")
    axes[0].set_ylabel("x (m, forward)")
    axes[0].invert_xaxis()
    axes[-1].legend(markerscale=5, fontsize=7)
    return _save(fig, out)


def plot_clusters(features: pd.DataFrame, levels: np.ndarray, out: Path) -> Path:
    """Figs. 11–12: levels in the px–py–TTC and vx–vy–TTC coordinate systems."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5))
    for i, (a, b) in enumerate((("x", "y"), ("vx", "vy"))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        for level in LEVELS:
            m = levels == level
            ax.scatter(
                features[a][m], features[b][m], features.ttc[m], s=2, c=COLORS[level], label=level
            )
        ax.scatter([0], [0], [0], marker="^", c="red", s=60)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.set_zlabel("TTC (s)")
    ax.legend(markerscale=5, fontsize=7)
    return _save(fig, out)


def clustering_figures(
    features: pd.DataFrame, found: LevelDiscovery, directory: Path
) -> list[Path]:
    """Figs. 8–12 for one dataset into ``directory``."""
    directory = Path(directory)
    return [
        plot_information_criteria(found.sweep.table, directory / "aic_bic.png"),
        plot_silhouettes(found.per_point_silhouettes, directory / "silhouettes.png"),
        plot_feature_sets(features, found, directory / "feature_sets.png"),
        plot_clusters(features, found.labels["level"].to_numpy(), directory / "clusters.png"),
    ]


def plot_timeline(timeline: pd.DataFrame, out: Path) -> Path:
    """Fig. 13: one track's path (grey) with predicted positions coloured by predicted level.

    Below: the true level and the k = 1 and k = T predictions (and Φ_ttc's) over time.
    """
    plt = _plt()
    _csv(timeline, out.with_suffix(".csv"))
    t_pred = sum(c.startswith("level_") and c[6:].isdigit() for c in timeline.columns)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 8), gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(timeline.y, timeline.x, color="grey", lw=2)
    for k in range(1, t_pred + 1):
        colors = [COLORS[v] for v in timeline[f"level_{k}"]]
        ax.scatter(timeline[f"pred_y_{k}"], timeline[f"pred_x_{k}"], c=colors, s=8)
    ax.scatter([0], [0], marker="^", c="red", s=60)
    ax.invert_xaxis()
    ax.set_xlabel("y (m, left +)")
    ax.set_ylabel("x (m, forward)")
    ax.set_title(f"track {timeline.track_id.iloc[0]}: predicted risk levels")
    rows = [("true", timeline.level_true), ("k=1", timeline.level_1)]
    rows.append((f"k={t_pred}", timeline[f"level_{t_pred}"]))
    if f"level_ttc_{t_pred}" in timeline:
        rows.append((f"Φ_ttc k={t_pred}", timeline[f"level_ttc_{t_pred}"]))
    for i, (_, levels) in enumerate(rows):
        bx.scatter(
            timeline.frame,
            np.full(len(timeline), -i),
            c=[COLORS[v] for v in levels],
            s=25,
            marker="s",
        )
    bx.set_yticks([-i for i in range(len(rows))], [r[0] for r in rows])
    bx.set_xlabel("observed frame")
    handles = [plt.Line2D([], [], marker="s", ls="", color=c, label=n) for n, c in COLORS.items()]
    bx.legend(handles=handles, fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.25))
    return _save(fig, out)


def plot_confusion(metrics: dict[str, Any], out: Path) -> Path:
    """Fig. 14: confusion matrices (rows true, columns predicted) of the model and baselines."""
    plt = _plt()
    panels = {"model": metrics, **metrics.get("baselines", {})}
    write_json({k: {"labels": v["labels"], "confusion": v["confusion"]} for k, v in panels.items()},
               out.with_suffix(".json"))  # fmt: skip
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False)
    for ax, (name, m) in zip(axes[0], panels.items(), strict=True):
        c = np.asarray(m["confusion"], dtype=float)
        share = c / max(c.sum(), 1)
        ax.imshow(c / np.maximum(c.sum(axis=1, keepdims=True), 1), cmap="Blues", vmin=0, vmax=1)
        for i in range(len(c)):
            for j in range(len(c)):
                ax.text(
                    j, i, f"{int(c[i, j])}\n{share[i, j]:.1%}", ha="center", va="center", fontsize=7
                )
        short = [lab.replace(" ", "\n") for lab in m["labels"]]
        ax.set_xticks(range(len(c)), short, fontsize=7)
        ax.set_yticks(range(len(c)), short, fontsize=7)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{name}: accuracy {m['accuracy']:.1%}")
    return _save(fig, out)


def plot_change_accuracy(metrics: dict[str, Any], out: Path) -> Path:
    """Level-change accuracy per horizon with 95 % bootstrap intervals over scenes, per view.

    One panel per view (runtime first, then ``views``), the model and its baselines side by side.
    """
    plt = _plt()
    views = {"runtime": metrics, **metrics.get("views", {})}
    rows = []
    for view, block in views.items():
        for name, per_k in block.get("change_accuracy_per_horizon", {}).items():
            for k, entry in per_k.items():
                low, high = entry["ci"]
                rows.append({"view": view, "predictor": name, "k": int(k),
                             "value": entry["value"], "low": low, "high": high})  # fmt: skip
    table = pd.DataFrame(rows, columns=["view", "predictor", "k", "value", "low", "high"])
    _csv(table, out.with_suffix(".csv"))
    fig, axes = plt.subplots(1, len(views), figsize=(5 * len(views), 3.6), squeeze=False)
    for ax, view in zip(axes[0], views, strict=True):
        part = table[table.view == view].dropna(subset=["value"])
        for i, (name, group) in enumerate(part.groupby("predictor", sort=False)):
            g = group.sort_values("k")
            x = g.k + (i - 1) * 0.12
            err = np.vstack([g.value - g.low, g.high - g.value]).clip(min=0)
            ax.errorbar(x, g.value, yerr=err, fmt="-o", ms=3, capsize=3, label=name)
        ax.set_title(f"{view} view: level-change accuracy")
        ax.set_xlabel("horizon k (frames)")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7)
    return _save(fig, out)


def evaluation_figures(
    metrics: dict[str, Any], timeline: pd.DataFrame, directory: Path
) -> list[Path]:
    """Figs. 13–14 (and level-change accuracy per horizon) for one dataset into ``directory``."""
    directory = Path(directory)
    out = [plot_confusion(metrics, directory / "confusion.png")]
    if len(timeline):
        out.append(plot_timeline(timeline, directory / "timeline.png"))
    if metrics.get("change_accuracy_per_horizon"):
        out.append(plot_change_accuracy(metrics, directory / "change_accuracy.png"))
    return out
