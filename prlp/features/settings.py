"""The feature settings a features table was built with, recorded in the table itself.

A features table holds numbers that depend on settings it does not show: the causal window
behind ``x_c, y_c``, the TTC cap, the rate, the gap rule. ``prlp features`` writes the settings
that shape the values into the Parquet file's metadata (:func:`settings_metadata`), and
``prlp predict`` given a features table checks them against the settings the model was trained
with (:func:`check_recorded`), so a table built another way is refused instead of served.

The interaction rule and ``min_track_frames`` are not settings of the values: they choose which
tracks are kept, and serving turns both off (:mod:`prlp.predict`). What they kept is recorded
apart (:data:`SELECTION_KEY`, :func:`selection_metadata`), so that the end-to-end evaluation can
say which population its numbers are about (:func:`population`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from prlp.config import FeatureParams
from prlp.errors import InputError, located

if TYPE_CHECKING:
    from prlp.features.pipeline import FeatureSummary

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


SELECTION_KEY = "prlp.features.selection"
"""The Parquet schema-metadata key holding what the length and interaction rules kept (JSON)."""
_RULE_WORDS = {
    True: (
        "tracks kept by min_track_frames and the interaction rule, both decided on the whole "
        "track (the paper's selection of interacting pedestrians); serving applies neither, so "
        "these numbers are about pedestrians known in hindsight to interact"
    ),
    False: (
        "segments kept by min_track_frames, decided on the whole segment (the interaction rule "
        "is off); serving predicts every segment from its min_obs-th frame"
    ),
}
SELECTION_RULE = _RULE_WORDS[True]
"""The scored population in words, with the default (interaction rule on) settings."""


def selection_metadata(summary: FeatureSummary, interaction_rule: bool) -> dict[str, str]:
    """Parquet metadata recording what the features stage's selection kept.

    Args:
        summary: The features stage's counts (rows kept and before the selection, short
            segments, tracks without interaction).
        interaction_rule: Whether the interaction rule was on.
    """
    content = {
        "rows": summary.rows,
        "rows_before_selection": summary.rows_before_selection,
        "short_segments": summary.short_segments,
        "no_interaction_tracks": summary.no_interaction,
        "interaction_rule": interaction_rule,
    }
    return {SELECTION_KEY: json.dumps(content, sort_keys=True)}


def population(metadata: Mapping[str, str]) -> dict[str, object]:
    """The population an evaluation of this features table scores, in words and shares.

    Returns:
        ``{"rule", "rows", "rows_before_selection", "kept_share", ...}``; only ``rule`` (with
        ``kept_share`` None) when the table records no selection (an older table).
    """
    out: dict[str, object] = {"rule": SELECTION_RULE, "kept_share": None}
    recorded = _recorded_selection(metadata)
    if recorded:
        out.update({k: recorded.get(k) for k in sorted(recorded)})
        out["rule"] = _RULE_WORDS[recorded.get("interaction_rule") is not False]
        before, rows = recorded.get("rows_before_selection"), recorded.get("rows")
        if isinstance(before, int) and isinstance(rows, int) and before > 0:
            out["kept_share"] = rows / before
    return out


def recorded_settings(params: FeatureParams) -> dict[str, float]:
    """The settings of ``params`` that a features table records."""
    return {key: getattr(params, key) for key in RECORDED}


def settings_metadata(params: FeatureParams) -> dict[str, str]:
    """Parquet metadata recording the settings of ``params`` (see the module docstring)."""
    return {METADATA_KEY: json.dumps(recorded_settings(params), sort_keys=True)}


def _recorded_selection(metadata: Mapping[str, str]) -> dict[str, object]:
    """The table's :data:`SELECTION_KEY` record ({} when absent or unreadable)."""
    try:
        recorded = json.loads(metadata.get(SELECTION_KEY, "null"))
    except json.JSONDecodeError:
        return {}
    return recorded if isinstance(recorded, dict) else {}


def check_servable(metadata: Mapping[str, str], source: str | Path) -> None:
    """Refuse a features table whose rows were chosen by what their tracks do later.

    The features stage keeps a segment only if it is ``min_track_frames`` long and (with the
    interaction rule) its whole track interacts: both decided with the track's future. Served
    predictions never depend on it, so such a table is not served; the tracks table is.

    Raises:
        InputError: The table records no selection, or its selection dropped rows.
    """
    recorded = _recorded_selection(metadata)
    rows, before = recorded.get("rows"), recorded.get("rows_before_selection")
    if isinstance(rows, int) and isinstance(before, int) and rows == before:
        return
    kept = f" (it kept {rows} of {before} states)" if isinstance(before, int) else ""
    raise InputError(
        located(
            source,
            "a features table of segments kept by the whole-track selection (min_track_frames, "
            f"the interaction rule){kept}: what it serves would depend on what each track does "
            "later; give the tracks table instead, so every pedestrian is predicted from its "
            "past only",
        )
    )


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
