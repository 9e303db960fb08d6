"""Risk prediction for new recordings: a bag or a tracks table in, a risk table out.

This is what a vehicle's warning system (or an analyst) runs against the champion model:
``prlp predict --model models:/prlp-risk@champion INPUT``. The model is loaded by
:func:`prlp.registry.serving.load_risk_model` (promoted versions only, safe formats only).
The input is turned into features the same way as in training (6.5 fps, LOWESS, relative
velocity, TTC) but *without* the interaction filter, so every observed pedestrian gets a risk
sequence.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from prlp.config import Params
from prlp.errors import InputError, located
from prlp.paths import is_bag
from prlp.schema import validate


def input_features(
    source: Path, params: Params, sensors: Path | None = None
) -> tuple[pd.DataFrame, int]:
    """Features of every pedestrian in a bag or a tracks/features table.

    Args:
        source: A bag, a tracks Parquet file, or a features Parquet file (used as is).
        params: Parameters (``features`` and ``ingest`` sections are used).
        sensors: Sensors file for a bag (None: topics found by type).

    Returns:
        The features table and the number of input tracks.
    """
    from prlp.features import compute_features
    from prlp.io import read_parquet

    if not source.exists():
        raise InputError(located(source, "no such file or bag"))
    if is_bag(source):
        from prlp.bags.ingest import ingest_bag

        tracks = ingest_bag(source, sensors, params.ingest).raise_for_status().tracks
        if tracks.empty:
            raise InputError(located(source, "no pedestrian was tracked in this bag"))
    else:
        table = read_parquet(source)
        if {"vx", "vy", "ttc"} <= set(table.columns):
            features = validate(table, "features", source)
            return features, int(features["track_id"].nunique())
        tracks = validate(table, "tracks", source)
    every_track = params.features.model_copy(
        update={"interaction": params.features.interaction.model_copy(update={"enabled": False})}
    )
    features = compute_features(tracks, every_track, source)
    return features, int(tracks["track_id"].nunique())


def predict_risk(model: Any, features: pd.DataFrame) -> pd.DataFrame:
    """Run the model and check its output is a risk table."""
    risk = pd.DataFrame(model.predict(features))
    if risk.empty:
        return risk
    return validate(risk, "risk", source="risk model output")
