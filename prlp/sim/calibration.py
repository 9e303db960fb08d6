"""Motion statistics of a features table, to calibrate the simulator against real tracks.

:func:`motion_stats` summarises what the models see, per state of a features table
(``prlp.features``: 6.5 fps, vehicle frame, relative velocity ``vx, vy``, ``ttc``):

* ``walk_speed``: the pedestrian's own (ground) speed, recovered from the relative velocity and
  the ego motion: ``v_ground = v_rel + (v_ego − ω·y, ω·x)`` in the vehicle frame;
* ``rel_speed``: ``|(vx, vy)|``, the speed relative to the vehicle;
* ``rel_accel``: the magnitude of the change of the relative velocity between frames (m/s²);
* ``ttc``: the time to collision of the closing states (``ttc`` below the cap);
* ``closing_share``: the share of states closing in on the vehicle (``ttc`` below the cap).

Each distribution is reported by its 10th, 50th and 90th percentiles. :func:`within_range`
compares a synthetic summary with several real ones: a statistic is in range when it lies
between the smallest and the largest real value (widened by a relative ``slack``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

QUANTILES = (0.1, 0.5, 0.9)
DISTRIBUTIONS = ("walk_speed", "rel_speed", "rel_accel", "ttc")


def _quantiles(values: np.ndarray) -> dict[str, float]:
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return {f"q{round(q * 100)}": float("nan") for q in QUANTILES}
    return {f"q{round(q * 100)}": float(np.quantile(values, q)) for q in QUANTILES}


def motion_stats(features: pd.DataFrame, fps: float, ttc_cap_s: float = 10.0) -> dict[str, object]:
    """Speed, acceleration and TTC distributions of a features table.

    Args:
        features: A features table (``track_id, t, x, y, vx, vy, ttc, ego_speed,
            ego_yaw_rate``).
        fps: Its frame rate (Hz).
        ttc_cap_s: The TTC cap (s): states at the cap are not closing.

    Returns:
        ``{name: {"q10", "q50", "q90"}}`` for every name of :data:`DISTRIBUTIONS`, plus
        ``closing_share`` (float) and ``states`` (int).
    """
    df = features.sort_values(["track_id", "t"], kind="stable")
    ids = df["track_id"].astype(str).to_numpy()
    first = np.r_[True, ids[1:] != ids[:-1]]
    second = np.r_[False, first[:-1]]
    vx, vy = df["vx"].to_numpy(float), df["vy"].to_numpy(float)
    x, y = df["x"].to_numpy(float), df["y"].to_numpy(float)
    ego_v = df["ego_speed"].fillna(0.0).to_numpy(float)
    omega = df["ego_yaw_rate"].fillna(0.0).to_numpy(float)
    valid = ~first  # the first frame of a track has no velocity (0 by definition)
    walk = np.hypot(vx + ego_v - omega * y, vy + omega * x)
    rel = np.hypot(vx, vy)
    accel = np.hypot(np.diff(vx, prepend=np.nan), np.diff(vy, prepend=np.nan)) * fps
    accel_ok = valid & ~second  # the second frame's change is from the 0 of the first
    ttc = df["ttc"].to_numpy(float)
    closing = ttc < ttc_cap_s - 1e-9
    out: dict[str, object] = {
        "walk_speed": _quantiles(walk[valid]),
        "rel_speed": _quantiles(rel[valid]),
        "rel_accel": _quantiles(accel[accel_ok]),
        "ttc": _quantiles(ttc[closing & valid]),
        "closing_share": float(closing[valid].mean()) if valid.any() else float("nan"),
        "states": len(df),
    }
    return out


def within_range(
    synthetic: Mapping[str, object], real: Mapping[str, Mapping[str, object]], slack: float = 0.1
) -> dict[str, tuple[float, float, float, bool]]:
    """Compare every statistic of ``synthetic`` with the range of the ``real`` summaries.

    Args:
        synthetic: A :func:`motion_stats` summary of synthetic tracks.
        real: Dataset name → its :func:`motion_stats` summary.
        slack: Relative widening of the real range (0.1 = 10 % either side).

    Returns:
        ``"<distribution>.<quantile>"`` (and ``closing_share``) → ``(value, low, high, ok)``.
    """
    rows: dict[str, tuple[float, float, float, bool]] = {}
    keys = [(d, q) for d in DISTRIBUTIONS for q in (f"q{round(q * 100)}" for q in QUANTILES)]
    for dist, q in [*keys, ("closing_share", None)]:

        def pick(summary: Mapping[str, object], dist: str = dist, q: str | None = q) -> float:
            value = summary[dist]
            return float(value[q] if q is not None else value)  # type: ignore[index,arg-type]

        values = [pick(s) for s in real.values()]
        low, high = min(values), max(values)
        width = slack * max(abs(low), abs(high))
        value = pick(synthetic)
        rows[dist if q is None else f"{dist}.{q}"] = (
            value,
            low,
            high,
            bool(low - width <= value <= high + width),
        )
    return rows
