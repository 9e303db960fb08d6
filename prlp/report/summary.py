"""Data summary of features tables: the paper's Table I and a Fig. 6-like distribution plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from prlp.io import atomic_path

FEATURE_LABELS: dict[str, str] = {
    "x": "Pos_x (m)",
    "y": "Pos_y (m)",
    "vx": "Vel_x (m/s)",
    "vy": "Vel_y (m/s)",
    "ttc": "TTC (s)",
}
"""Features shown in the distribution figure, with the paper's axis names."""

PAPER_TABLE_I: dict[str, dict[str, float]] = {
    "Campus": {"tracks": 65, "points": 1611, "rate_fps": 6.5},
    "City": {"tracks": 62, "points": 1174, "rate_fps": 6.5},
}
"""The paper's Table I (its own, non-public recordings), for comparison."""


def table_one(features: pd.DataFrame) -> pd.DataFrame:
    """Per-dataset counts like the paper's Table I.

    Args:
        features: A features table (one or several datasets).

    Returns:
        One row per dataset (index ``dataset``) with ``tracks``, ``points``, ``rate_fps`` (median
        sampling rate from consecutive ``t``), ``scenes``, ``mean_track_s`` (mean duration) and
        ``mean_points`` per track.
    """
    rows = []
    for name, df in features.groupby("dataset", sort=True):
        per_track = df.groupby("track_id")["t"]
        steps = per_track.diff().dropna().to_numpy()
        duration = (per_track.max() - per_track.min()).to_numpy()
        tracks = int(df["track_id"].nunique())
        rows.append(
            {
                "dataset": str(name),
                "tracks": tracks,
                "points": len(df),
                "rate_fps": float(1.0 / np.median(steps)) if len(steps) else float("nan"),
                "scenes": int(df["scene"].nunique()),
                "mean_track_s": float(duration.mean()),
                "mean_points": len(df) / tracks,
            }
        )
    return pd.DataFrame(rows).set_index("dataset")


def feature_quantiles(features: pd.DataFrame) -> dict[str, dict[str, dict[str, float]]]:
    """Box-plot numbers (5 %, 25 %, 50 %, 75 %, 95 %) of every feature, per dataset.

    Args:
        features: A features table.

    Returns:
        ``{dataset: {feature: {"q05": ..., "q25": ..., "median": ..., "q75": ..., "q95": ...}}}``.
    """
    names = {"q05": 0.05, "q25": 0.25, "median": 0.5, "q75": 0.75, "q95": 0.95}
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, df in features.groupby("dataset", sort=True):
        out[str(name)] = {
            col: {k: float(df[col].quantile(q)) for k, q in names.items()} for col in FEATURE_LABELS
        }
    return out


def plot_feature_distributions(features: pd.DataFrame, path: str | Path) -> Path:
    """Save box plots of ``x, y, vx, vy, ttc`` per dataset (like the paper's Fig. 6) as PNG.

    Boxes span the 25th–75th percentiles with the median line; whiskers reach 1.5 IQR; outliers
    are not drawn.

    Args:
        features: A features table (one or several datasets).
        path: PNG file to write (atomically).

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    datasets = sorted(features["dataset"].unique())
    fig, axes = plt.subplots(1, len(FEATURE_LABELS), figsize=(3.0 * len(FEATURE_LABELS), 3.6))
    for ax, (col, label) in zip(axes, FEATURE_LABELS.items(), strict=True):
        data = [features.loc[features["dataset"] == d, col].to_numpy() for d in datasets]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(datasets) + 1), datasets, rotation=30, ha="right")
        ax.set_title(label)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Feature distributions per dataset")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return path
