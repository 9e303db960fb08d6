"""Tracks → features (paper section 2.1): split, smooth, resample, velocity, TTC, interaction.

Per track, in this order:

1. **Split** where consecutive observations are more than ``max_gap_s`` apart (the first
   segment keeps the track id, the later ones get a ``#k`` suffix, k = 1, 2, ... in time order:
   a gap never renames the rows before it).
2. **Smooth** ``x(t)`` and ``y(t)`` with LOWESS (statsmodels) at the native rate, so that every
   observation contributes: the window ``lowess_window_s`` becomes the fraction
   ``window / duration`` of the segment (at least 3 points), ``delta`` = 1 % of the duration.
3. **Resample** to ``fps`` by linear interpolation in time from the segment's first
   observation (``t = t0 + k/fps``, ``frame = k``); ego speed and yaw rate take their newest
   sample at or before each grid time (model inputs: never a later sample).
4. **Drop** segments shorter than ``min_track_frames`` resampled frames.
5. **Relative velocity** (eqs. 2–3, 0 on the first frame) and **TTC** (eq. 4, capped).
6. **Runtime view**: ``x_c, y_c, vx_c, vy_c, ttc_c`` from the past-only filter of
   :mod:`prlp.features.causal` applied to the *raw* observations of the segment (a one-sided
   local linear fit over ``causal_window_s``), evaluated at the same resampled times. Model
   inputs at run time come from these; ``x, y, vx, vy, ttc`` (the paper view) stay the truth.
7. **Interaction rule** (:mod:`prlp.features.interaction`) drops tracks that never interact.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from prlp.config import FeatureParams
from prlp.errors import InputError, located
from prlp.features.causal import CAUSAL_COLUMNS, causal_positions, causal_state
from prlp.features.interaction import interacting_tracks
from prlp.features.kinematics import relative_velocity, time_to_collision
from prlp.schema import validate
from prlp.timeseries import hold_newest

CARRIED = ("dataset", "scene", "source")
EGO_INPUTS = ("ego_speed", "ego_yaw_rate")
"""Model inputs carried to the grid causally (:func:`prlp.timeseries.hold_newest`), both views."""


@dataclass
class FeatureSummary:
    """What the feature stage kept and dropped (counts of tracks and rows).

    ``rows_without_ego`` counts kept rows whose ego speed or yaw rate is unknown: models that read
    ego motion (the ego frame, ``trajectory.extra_inputs``) take it as 0 there.
    ``rows_before_selection`` counts the grid rows of every segment before the length and
    interaction rules drop any (what serving, which applies neither rule, would see).
    """

    input_tracks: int = 0
    input_rows: int = 0
    segments: int = 0
    short_segments: int = 0
    no_interaction: int = 0
    tracks: int = 0
    rows: int = 0
    rows_without_ego: int = 0
    rows_before_selection: int = 0

    def to_dict(self) -> dict[str, int]:
        """The counts as a plain dict (for JSON and logs)."""
        return asdict(self)


def split_at_gaps(t: np.ndarray, max_gap_s: float) -> list[slice]:
    """Slices of a sorted time vector between gaps longer than ``max_gap_s``.

    Args:
        t: Increasing times (s).
        max_gap_s: Largest allowed step inside a segment (s).

    Returns:
        Consecutive slices covering ``t``.
    """
    cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    bounds = [0, *cuts.tolist(), len(t)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


def lowess_smooth(
    t: np.ndarray, values: np.ndarray, window_s: float, iterations: int
) -> np.ndarray:
    """LOWESS-smooth ``values(t)`` with a window given in seconds.

    Args:
        t: Increasing times (s).
        values: Samples at ``t``.
        window_s: Width of the local regression window (s).
        iterations: Robustifying iterations (statsmodels ``it``).

    Returns:
        Smoothed values at ``t`` (unchanged when fewer than 3 samples).
    """
    n = len(t)
    duration = float(t[-1] - t[0]) if n else 0.0
    if n < 3 or duration <= 0:
        return values.astype(float)
    from statsmodels.nonparametric.smoothers_lowess import lowess

    frac = min(1.0, max(window_s / duration, 3.0 / n))
    return lowess(values, t, frac=frac, it=iterations, delta=0.01 * duration, return_sorted=False)


def resample_times(t0: float, t1: float, fps: float) -> np.ndarray:
    """The grid ``t0 + k/fps`` for ``k = 0, 1, ...`` up to ``t1`` (inclusive, 1e-9 s slack)."""
    count = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    return t0 + np.arange(count) / fps


def segment_features(seg: pd.DataFrame, track_id: str, params: FeatureParams) -> pd.DataFrame:
    """Smooth, resample and compute v and TTC for one gap-free segment of a track.

    Args:
        seg: The segment's tracks rows, sorted by ``t``.
        track_id: Id of the output track.
        params: Feature parameters.

    Returns:
        The segment's features rows (not validated); empty if shorter than
        ``min_track_frames`` after resampling.
    """
    t = seg["t"].to_numpy(dtype=float)
    grid = resample_times(t[0], t[-1], params.fps)
    if len(grid) < params.min_track_frames:
        return pd.DataFrame()
    xy = np.column_stack(
        [
            np.interp(
                grid,
                t,
                lowess_smooth(
                    t,
                    seg[c].to_numpy(dtype=float),
                    params.lowess_window_s,
                    params.lowess_iterations,
                ),
            )
            for c in ("x", "y")
        ]
    )
    v = relative_velocity(xy, 1.0 / params.fps)
    ttc = time_to_collision(xy[:, 0], xy[:, 1], v[:, 0], v[:, 1], params.ttc_cap_s)
    causal = causal_state(
        causal_positions(t, seg[["x", "y"]].to_numpy(dtype=float), grid, params.causal_window_s),
        params.fps,
        params.ttc_cap_s,
    )
    n = len(grid)
    columns: dict[str, object] = {c: np.full(n, seg[c].iloc[0], dtype=object) for c in CARRIED}
    columns |= {"track_id": np.full(n, track_id, dtype=object), "frame": np.arange(n), "t": grid}
    columns |= {"x": xy[:, 0], "y": xy[:, 1]}
    columns |= {c: hold_newest(grid, t, seg[c].to_numpy(dtype=float)) for c in EGO_INPUTS}
    columns |= {"vx": v[:, 0], "vy": v[:, 1], "ttc": ttc}
    columns |= {name: causal[:, j] for j, name in enumerate(CAUSAL_COLUMNS)}
    return pd.DataFrame(columns)  # one construction: column-by-column inserts are slow


def build_features(
    tracks: pd.DataFrame, params: FeatureParams, source: str | Path | None = None
) -> tuple[pd.DataFrame, FeatureSummary]:
    """Compute the features table and a summary of what was dropped.

    Args:
        tracks: A tracks table (validated here).
        params: The ``features`` section of params.yaml.
        source: File the tracks came from, named in errors.

    Returns:
        ``(features, summary)``; features is validated against the features schema.

    Raises:
        SchemaError: The tracks table is invalid (missing column, NaN position, empty...).
        InputError: No track survives the length and interaction rules.
    """
    tracks = validate(tracks, "tracks", source).sort_values(["track_id", "t"], kind="stable")
    # Interpolation needs strictly increasing times: keep the first of repeated timestamps.
    tracks = tracks.drop_duplicates(["track_id", "t"], keep="first")
    summary = FeatureSummary(input_tracks=int(tracks["track_id"].nunique()), input_rows=len(tracks))
    parts: list[pd.DataFrame] = []
    for track_id, group in tracks.groupby("track_id", sort=True):
        slices = split_at_gaps(group["t"].to_numpy(dtype=float), params.max_gap_s)
        summary.segments += len(slices)
        for k, part in enumerate(slices):
            # the first segment keeps the track id, so a later gap renames no earlier row
            name = str(track_id) if k == 0 else f"{track_id}#{k}"
            seg = segment_features(group.iloc[part], name, params)
            if seg.empty:
                summary.short_segments += 1
                times = group["t"].to_numpy(dtype=float)[part]
                summary.rows_before_selection += len(
                    resample_times(times[0], times[-1], params.fps)
                )
            else:
                parts.append(seg)
                summary.rows_before_selection += len(seg)
    if not parts:
        raise InputError(
            located(source, f"no track has {params.min_track_frames} frames at {params.fps} fps")
        )
    features = pd.concat(parts, ignore_index=True)
    if params.interaction.enabled:
        keep = interacting_tracks(features, params.interaction)
        summary.no_interaction = int((~keep).sum())
        features = features[features["track_id"].map(keep).to_numpy(dtype=bool)]
        if features.empty:
            raise InputError(located(source, "no track passes the interaction rule"))
    features = validate(features, "features", source)
    summary.tracks = int(features["track_id"].nunique())
    summary.rows = len(features)
    summary.rows_without_ego = int(features[list(EGO_INPUTS)].isna().any(axis=1).sum())
    return features, summary


def compute_features(
    tracks: pd.DataFrame, params: FeatureParams, source: str | Path | None = None
) -> pd.DataFrame:
    """Tracks → validated features table (see the module docstring for the steps).

    Args:
        tracks: A tracks table.
        params: The ``features`` section of params.yaml.
        source: File the tracks came from, named in errors.

    Returns:
        The features table: tracks columns at ``params.fps`` plus ``vx, vy, ttc`` and the
        runtime-view columns ``x_c, y_c, vx_c, vy_c, ttc_c``.
    """
    return build_features(tracks, params, source)[0]
