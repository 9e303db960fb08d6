"""The ADE-vs-T_pred figure (paper Fig. 7) with both models, as PNG and as a DVC plots CSV.

Both show the runtime view (the metrics' top level); the PNG adds the paper view's curves
(dotted) when the study has one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prlp.io import atomic_path

# Paper Fig. 7 (LSTM ADE, m, T_pred = 1..8) for the datasets standing in for City and Campus.
PAPER_ADE = {
    "kitti": (
        "paper City",
        [0.063018, 0.104408, 0.135605, 0.185838, 0.29831, 0.483684, 0.765843, 0.582529],
    ),
    "vci-dut": (
        "paper Campus",
        [0.013996, 0.036183, 0.163453, 0.195431, 0.191784, 0.3653, 0.456102, 0.440315],
    ),
}
MODELS = {"lstm": "LSTM", "cv": "constant velocity"}


def write_plot_csv(result: dict[str, Any], path: str | Path) -> Path:
    """Write ``t_pred,ade_lstm,ade_cv,fde_lstm,fde_cv``, one row per horizon, for ``dvc plots``."""
    lines = ["t_pred," + ",".join(f"{m}_{k}" for m in ("ade", "fde") for k in MODELS)]
    for i, t in enumerate(result["t_pred_study"]):
        cells = [f"{result[m][k][i]:.6f}" for m in ("ade", "fde") for k in MODELS]
        lines.append(f"{t}," + ",".join(cells))
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path


def write_plot_png(result: dict[str, Any], dataset: str, path: str | Path) -> Path:
    """Draw ADE against T_pred for the LSTM, the baseline and (dashed) the paper's LSTM."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    horizons = result["t_pred_study"]
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    for model, label in MODELS.items():
        ax.plot(horizons, result["ade"][model], marker="o", label=f"{label} (runtime)")
    paper = result.get("views", {}).get("paper")
    if paper:
        for model, label in MODELS.items():
            ax.plot(paper["t_pred_study"], paper["ade"][model], ":", marker=".",
                    label=f"{label} (paper view)")  # fmt: skip
    if dataset in PAPER_ADE:
        label, values = PAPER_ADE[dataset]
        ts = [t for t in horizons if 1 <= t <= len(values)]
        ax.plot(ts, [values[t - 1] for t in ts], "k--", alpha=0.5, label=f"{label} (Fig. 7)")
    ax.axvline(result["t_pred"], color="grey", lw=0.8, ls=":")
    ax.set_xlabel("T_pred (frames)")
    ax.set_ylabel("ADE (m)")
    group_by = result.get("group_by", "track")
    repeats = result.get("repeats", 1)
    view = result.get("view", "runtime")
    ax.set_title(
        f"{dataset} ({view} view): {result['folds']}-fold CV by {group_by} × {repeats}",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
