"""Risk prediction for new recordings: a bag or a tracks table in, a risk table out.

This is what a vehicle's warning system (or an analyst) runs against the champion model:
``prlp predict --model models:/prlp-risk@champion INPUT``. The model is loaded by
:func:`prlp.registry.serving.load_risk_model` (promoted versions only, safe formats only).
The input is turned into features the same way as in training, with the settings the model
records (:attr:`prlp.predictor.RiskPredictor.features`: rate, causal window, gaps, TTC cap; and
for a bag :attr:`~prlp.predictor.RiskPredictor.ingest`, the perception), not those of the
current folder's params.yaml; but *without* the interaction filter and
the ``min_track_frames`` length rule, so every observed pedestrian gets a risk sequence from
its ``min_obs``-th frame on (both rules look at the whole track, i.e. at the future: a served
prediction never depends on what the track does later).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from prlp.config import FeatureParams, IngestParams, Params
from prlp.errors import InputError, located
from prlp.paths import is_bag
from prlp.schema import validate

SERVED_MIN_TRACK_FRAMES = 2
"""The smallest track the features accept: serving predicts once ``min_obs`` frames are seen."""


LOCAL_INGEST_KEYS = ("sensors", "onnx_model", "lock_timeout_s")
"""Ingest settings that name this machine's files or limits: always the local params'."""


def input_features(
    source: Path,
    params: Params,
    sensors: Path | None = None,
    features: FeatureParams | None = None,
    ingest: IngestParams | None = None,
) -> tuple[pd.DataFrame, int]:
    """Features of every pedestrian in a bag or a tracks/features table.

    Args:
        source: A bag, a tracks Parquet file, or a features Parquet file written by
            ``prlp features`` (used as is when the settings it records are the model's and its
            selection dropped nothing: :mod:`prlp.features.settings`).
        params: Parameters (the ``ingest`` section perceives a bag; ``features`` when the
            ``features`` argument is None).
        sensors: Sensors file for a bag (None: topics found by type).
        features: The model's feature settings (:attr:`RiskPredictor.features`).
        ingest: The model's perception settings (:attr:`RiskPredictor.ingest`): a bag is
            perceived with them (but for :data:`LOCAL_INGEST_KEYS`, taken from ``params``);
            None: with ``params.ingest``.

    Returns:
        The features table and the number of input tracks.
    """
    from prlp.features import compute_features
    from prlp.features.settings import check_recorded, check_servable
    from prlp.io import read_parquet, read_parquet_metadata

    if not source.exists():
        raise InputError(located(source, "no such file or bag"))
    if is_bag(source):
        from prlp.bags.ingest import ingest_bag

        perception = params.ingest
        if ingest is not None:
            local = {key: getattr(params.ingest, key) for key in LOCAL_INGEST_KEYS}
            perception = ingest.model_copy(update=local)
        tracks = ingest_bag(source, sensors, perception).raise_for_status().tracks
        if tracks.empty:
            raise InputError(located(source, "no pedestrian was tracked in this bag"))
    else:
        table = read_parquet(source)
        if {"vx", "vy", "ttc"} <= set(table.columns):
            metadata = read_parquet_metadata(source)
            check_recorded(metadata, features or params.features, source)
            check_servable(metadata, source)
            features = validate(table, "features", source)
            return features, int(features["track_id"].nunique())
        tracks = validate(table, "tracks", source)
    settings = features or params.features
    every_track = settings.model_copy(
        update={
            "interaction": settings.interaction.model_copy(update={"enabled": False}),
            "min_track_frames": SERVED_MIN_TRACK_FRAMES,
        }
    )
    features = compute_features(tracks, every_track, source)
    return features, int(tracks["track_id"].nunique())


def missing_inputs_warning(model: Any, features: pd.DataFrame) -> str | None:
    """A warning when the model reads ego motion the input lacks (None when nothing is amiss).

    A trajectory model with ego inputs (the ego frame, ``trajectory.extra_inputs``) takes an
    unknown ego speed or yaw rate as 0, the vehicle at rest: its prediction is then not the
    one it was trained to make.
    """
    columns = getattr(getattr(model, "trajectory", None), "input_columns", ()) or ()
    ego = [c for c in columns if c.startswith("ego_") and c in features.columns]
    if not ego:
        return None
    without = int(features[ego].isna().any(axis=1).sum())
    if not without:
        return None
    return (
        f"{without} of {len(features)} rows have no {' or '.join(ego)}; the model reads ego "
        "motion and takes them as 0 (the vehicle at rest) there"
    )


def predict_risk(model: Any, features: pd.DataFrame) -> pd.DataFrame:
    """Run the model and check its output is a risk table."""
    risk = pd.DataFrame(model.predict(features))
    if risk.empty:
        return risk
    return validate(risk, "risk", source="risk model output")
