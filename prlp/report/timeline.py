"""Per-pedestrian risk timelines of predictions (like the paper's Fig. 13).

Left: the observed path with each state coloured by the level Φ_all predicts for its last
horizon; right: the same with the TTC-only classifier Φ_ttc (when the model has one); below: the
predicted level of every horizon k over time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from prlp import LEVELS
from prlp.io import atomic_path

COLORS: dict[str, str] = {
    "Independently Safe": "#2e7d32",
    "Jointly Safe": "#9ccc65",
    "Dangerous": "#c62828",
    "Alert": "#ff9800",
}


def plot_prediction_timeline(risk: pd.DataFrame, track_id: str, out: Path) -> Path:
    """Write the timeline PNG of one track from a risk table (``prlp.schema.RISK``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = risk[risk["track_id"] == track_id].sort_values(["frame", "k"])
    t_pred = int(rows["k"].max())
    last = rows[rows["k"] == t_pred]
    first = rows[rows["k"] == 1]
    has_ttc = "level_ttc" in rows.columns
    fig = plt.figure(figsize=(10, 7))
    grid = fig.add_gridspec(2, 2, height_ratios=[2, 1])
    panels = [("Φ_all", "level")] + ([("Φ_ttc (TTC only)", "level_ttc")] if has_ttc else [])
    for i, (name, column) in enumerate(panels):
        ax = fig.add_subplot(grid[0, i])
        ax.plot(first["y"], first["x"], color="0.7", lw=1.5, zorder=1)
        ax.scatter(
            last["y"], last["x"], c=[COLORS.get(v, "k") for v in last[column]], s=14, zorder=2
        )
        ax.scatter([0], [0], marker="^", c="k", s=60)
        ax.invert_xaxis()
        ax.set_xlabel("y (m, left +)")
        ax.set_ylabel("x (m, forward)")
        ax.set_title(f"{name}: level at k={t_pred}")
    bx = fig.add_subplot(grid[1, :])
    for k in range(1, t_pred + 1):
        at_k = rows[rows["k"] == k]
        bx.scatter(
            at_k["t"],
            np.full(len(at_k), k),
            c=[COLORS.get(v, "k") for v in at_k["level"]],
            marker="s",
            s=18,
        )
    bx.set_ylabel("horizon k (frames)")
    bx.set_xlabel("observation time t (s)")
    return _finish(fig, bx, f"pedestrian {track_id}: predicted risk-level sequence", out, -0.3)


def timeline_agreement(timeline: pd.DataFrame, fps: float = 6.5) -> tuple[int, int]:
    """Count the timeline's predictions that disagree with the truth they predicted.

    A prediction ``level_k`` made at ``t`` is compared with the true level of the row at
    ``t + k / fps`` (within half a frame), over every horizon k.

    Returns:
        ``(wrong, compared)``.
    """
    rows = timeline.sort_values("t")
    t = rows["t"].to_numpy(dtype=float)
    truth = rows["level_true"].to_numpy()
    wrong = total = 0
    for name in (c for c in rows.columns if c.startswith("level_") and c[6:].isdigit()):
        target = t + int(name[6:]) / fps
        j = np.clip(np.searchsorted(t, target), 1, max(len(t) - 1, 1))
        near = np.where(np.abs(t[j - 1] - target) < np.abs(t[j] - target), j - 1, j)
        ok = np.abs(t[near] - target) < 0.5 / fps
        total += int(ok.sum())
        wrong += int((truth[near][ok] != rows[name].to_numpy()[ok]).sum())
    return wrong, total


def plot_true_vs_predicted(timeline: pd.DataFrame, out: Path, fps: float = 6.5) -> Path:
    """Fig. 13 for a safety reviewer: one pedestrian's true level and each horizon's prediction.

    ``timeline`` is the end-to-end evaluation's timeline table (``plots/risk/<ds>/timeline.csv``:
    one row per origin frame with ``t, x, y, level_true`` and ``level_k, pred_x_k, pred_y_k``
    for k = 1..T). Left: the path, each state coloured by its true level. Right: time runs
    along x; the top row is the true level at each time, row k below is what the model said
    k frames earlier about that same time, so a wrong prediction is a colour that differs
    from the top row's in its column.

    Args:
        timeline: The timeline table of one track.
        out: PNG to write.
        fps: Frame rate of the table (the horizon step).

    Returns:
        ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = timeline.sort_values("t").reset_index(drop=True)
    names = [c for c in rows.columns if c.startswith("level_") and c[6:].isdigit()]
    horizons = sorted(int(c[6:]) for c in names)
    t = rows["t"].to_numpy(dtype=float)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1, 2]})
    ax.plot(rows["y"], rows["x"], color="0.75", lw=1.5, zorder=1)
    ax.scatter(rows["y"], rows["x"], c=[COLORS.get(v, "k") for v in rows["level_true"]], s=16)
    ax.scatter([0], [0], marker="^", c="k", s=70)
    ax.invert_xaxis()
    ax.set_xlabel("y (m, left +)")
    ax.set_ylabel("x (m, forward)")
    ax.set_title("path, coloured by the true level")
    bx.scatter(t, np.zeros(len(t)), c=[COLORS.get(v, "k") for v in rows["level_true"]],
               marker="s", s=40)  # fmt: skip
    for k in horizons:
        levels = rows[f"level_{k}"].to_numpy()
        bx.scatter(t + k / fps, np.full(len(t), k), c=[COLORS.get(v, "k") for v in levels],
                   marker="s", s=40)  # fmt: skip
    wrong, total = timeline_agreement(rows, fps)
    bx.set_yticks([0, *horizons], ["true", *[f"said {k} ahead" for k in horizons]])
    bx.invert_yaxis()
    bx.set_xlabel("time (s)")
    share = f"{wrong}/{total} predictions wrong" if total else "no overlap with the truth"
    bx.set_title(f"true level and the predictions made for each time ({share})")
    title = f"risk timeline of pedestrian {rows['track_id'].iloc[0]} (paper Fig. 13)"
    return _finish(fig, bx, title, out, -0.18)


def _finish(fig: Any, legend_ax: Any, title: str, out: Path, legend_y: float) -> Path:
    """Level legend under ``legend_ax``, title, then write the PNG atomically and close."""
    import matplotlib.pyplot as plt

    handles = [plt.Line2D([], [], marker="s", ls="", color=COLORS[n], label=n) for n in LEVELS]
    legend_ax.legend(
        handles=handles, fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, legend_y)
    )
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90, metadata={"Software": None})
    plt.close(fig)
    return out
