"""The feature settings a features table was built with, recorded in the table itself.

A features table holds numbers that depend on settings it does not show: the causal window
behind ``x_c, y_c``, the TTC cap, the rate, the gap rule. ``prlp features`` writes the settings
that shape the values into the Parquet file's metadata (:func:`settings_metadata`), and
``prlp predict`` given a features table checks them against the settings the model was trained
with (:func:`check_recorded`), so a table built another way is refused instead of served.

The interaction rule and ``min_track_frames`` are not recorded: they choose which tracks are
kept, not the values, and serving turns both off (:mod:`prlp.predict`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

from prlp.config import FeatureParams
from prlp.errors import InputError, located

METADATA_KEY = "prlp.features"
"""The Parquet schema-metadata key holding the settings (JSON)."""
RECORDED = (
    "fps",
    "max_gap_s",
    "lowess_window_s",
    "lowess_iterations",
    "causal_window_s",
    "ttc_cap_s",
)
"""The settings that shape a features table's values."""


def recorded_settings(params: FeatureParams) -> dict[str, float]:
    """The settings of ``params`` that a features table records."""
    return {key: getattr(params, key) for key in RECORDED}


def settings_metadata(params: FeatureParams) -> dict[str, str]:
    """Parquet metadata recording the settings of ``params`` (see the module docstring)."""
    return {METADATA_KEY: json.dumps(recorded_settings(params), sort_keys=True)}


def check_recorded(metadata: Mapping[str, str], params: FeatureParams, source: str | Path) -> None:
    """Refuse a features table not built with the settings of ``params``.

    Args:
        metadata: The table's Parquet schema metadata.
        params: The settings the model was trained with.
        source: The table's file, named in errors.

    Raises:
        InputError: The table records no settings (another tool or an older prlp wrote it),
            or its settings differ (each differing key named with both values).
    """
    text = metadata.get(METADATA_KEY)
    if text is None:
        raise InputError(
            located(
                source,
                "a features table that records no feature settings (not written by prlp "
                "features): give the tracks table instead, so the features are built with the "
                "model's settings",
            )
        )
    try:
        recorded = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(located(source, f"unreadable {METADATA_KEY} metadata: {exc}")) from exc
    if not isinstance(recorded, dict):
        raise InputError(located(source, f"{METADATA_KEY} metadata is not a mapping"))
    expected = recorded_settings(params)
    differ = [
        f"{key} {recorded.get(key)!r} (model {value!r})"
        for key, value in expected.items()
        if not _same(recorded.get(key), value)
    ]
    if differ:
        raise InputError(
            located(
                source,
                "built with other feature settings than the model's: "
                + ", ".join(differ)
                + "; give the tracks table instead",
            )
        )


def _same(recorded: object, expected: float) -> bool:
    if isinstance(recorded, bool) or not isinstance(recorded, int | float):
        return False
    return math.isclose(float(recorded), float(expected), rel_tol=1e-9, abs_tol=1e-12)
