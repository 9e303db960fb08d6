"""Per-pedestrian risk timelines of predictions (like the paper's Fig. 13).

Left: the observed path with each state coloured by the level Φ_all predicts for its last
horizon; right: the same with the TTC-only classifier Φ_ttc (when the model has one); below: the
predicted level of every horizon k over time.
"""

from __future__ import annotations

from pathlib import Path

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
    handles = [plt.Line2D([], [], marker="s", ls="", color=COLORS[n], label=n) for n in LEVELS]
    bx.legend(handles=handles, fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.3))
    fig.suptitle(f"pedestrian {track_id}: predicted risk-level sequence")
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90, metadata={"Software": None})
    plt.close(fig)
    return out
