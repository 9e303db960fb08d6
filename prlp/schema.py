"""Arrow schemas of the tables passed between stages, and the one validation used at every boundary.

Tables (see DESIGN.md):

* **tracks**: pedestrian positions in the vehicle frame (origin rear-axle midpoint, x forward,
  y left, metres), one row per track and frame.
* **features**: tracks resampled to the feature rate and smoothed, plus relative velocity
  ``vx, vy`` (m/s) and ``ttc`` (s, capped) — the paper view (whole-track LOWESS) — and the
  same state from a past-only filter, ``x_c, y_c, vx_c, vy_c, ttc_c`` (the runtime view).
* **risk**: per observed state and horizon ``k``: predicted state, level name and per-level
  probabilities.
* **manifest**: one row per ingested or quarantined drive bag (:data:`MANIFEST`), beside the
  per-bag tracks partitions (:mod:`prlp.bags.partitions`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from prlp import LEVELS
from prlp.errors import SchemaError, located


def _fields(kind: pa.DataType, *names: str, nullable: bool = False) -> list[pa.Field]:
    """Fields of one type (non-null unless ``nullable``), in the order named."""
    return [pa.field(name, kind, nullable=nullable) for name in names]


_ROW_KEY = [
    *_fields(pa.string(), "dataset", "scene", "track_id"),
    *_fields(pa.int64(), "frame"),
    *_fields(pa.float64(), "t"),
]
"""The identity of a state: which pedestrian, at which frame and time (tracks and risk).

``frame`` is the sensor frame in a tracks table, but the index on the segment's 6.5 fps grid
(from 0 at its first sample, again from 0 after a gap renames it ``#k``) in features and risk
tables: join a risk table to its tracks on ``track_id`` and the nearest ``t`` at or before,
never on ``frame``.
"""

TRACKS = pa.schema(
    [
        *_ROW_KEY,
        *_fields(pa.float64(), "x", "y"),
        *_fields(pa.float64(), "ego_speed", "ego_yaw_rate", nullable=True),
        *_fields(pa.string(), "source"),
    ]
)

FEATURES = pa.schema(
    [
        *TRACKS,
        *_fields(pa.float64(), "vx", "vy", "ttc"),
        # Runtime view: the same state from a past-only filter (prlp.features.causal).
        *_fields(pa.float64(), "x_c", "y_c", "vx_c", "vy_c", "ttc_c"),
    ]
)

RISK = pa.schema(
    [
        *_ROW_KEY,
        *_fields(pa.int64(), "k"),
        *_fields(pa.float64(), "x", "y", "vx", "vy", "ttc"),
        *_fields(pa.string(), "level"),
        *_fields(pa.float64(), *(f"p_{name.lower().replace(' ', '_')}" for name in LEVELS)),
    ]
)

MANIFEST = pa.schema(
    [
        pa.field("bag_id", pa.string(), nullable=False),  # sha256:<hex> of the bag's bytes
        pa.field("name", pa.string(), nullable=False),  # file or folder name of the bag
        pa.field("scene", pa.string(), nullable=False),  # <stem>-<8 hex of bag_id>, unique
        pa.field("status", pa.string(), nullable=False),  # ingested | quarantined
        pa.field("error", pa.string(), nullable=True),  # why it was quarantined (one line)
        pa.field("error_type", pa.string(), nullable=True),  # class of that error (BagError)
        pa.field("path", pa.string(), nullable=False),  # where the bag is (as given / in store)
        pa.field("format", pa.string(), nullable=False),  # ros1 | sqlite3 | mcap | ""
        pa.field("start_ns", pa.int64(), nullable=False),  # first log time, -1 if unknown
        pa.field("duration_s", pa.float64(), nullable=True),
        pa.field("message_counts", pa.string(), nullable=False),  # JSON topic -> count
        pa.field("frames", pa.int64(), nullable=False),
        pa.field("tracks", pa.int64(), nullable=False),
        pa.field("rows", pa.int64(), nullable=False),
        pa.field("dropped_points", pa.int64(), nullable=False),
        pa.field("ingest_key", pa.string(), nullable=False),  # hash of ingest params + sensors
        pa.field("partition", pa.string(), nullable=True),  # tracks/<hex>.parquet (store-relative)
    ]
)
"""The one manifest of ingested bags (``prlp ingest`` and the ingest flow): one row per bag id."""

MANIFEST_STATUSES: tuple[str, ...] = ("ingested", "quarantined")

SCHEMAS: dict[str, pa.Schema] = {
    "tracks": TRACKS,
    "features": FEATURES,
    "risk": RISK,
    "manifest": MANIFEST,
}
KEYS: dict[str, tuple[str, ...]] = {
    "tracks": ("track_id", "frame"),
    "features": ("track_id", "frame"),
    "risk": ("track_id", "frame", "k"),
    "manifest": ("bag_id",),
}
ORDERED_IN_TIME = ("tracks", "features")
"""Tables whose ``t`` must not decrease along a track's frames."""
FINITE_COLUMNS: dict[str, tuple[str, ...]] = {
    "tracks": ("t", "x", "y"),
    "features": ("t", "x", "y", "vx", "vy", "ttc", "x_c", "y_c", "vx_c", "vy_c", "ttc_c"),
    "risk": ("x", "y", "vx", "vy", "ttc"),
    "manifest": (),
}


def probability_column(level: str) -> str:
    """Column name of the probability of ``level`` in the risk table (``p_dangerous``...)."""
    return f"p_{level.lower().replace(' ', '_')}"


def probability_columns(proba: np.ndarray) -> dict[str, np.ndarray]:
    """``{p_<level>: column}`` of probabilities (n, 4) in :data:`prlp.LEVELS` order."""
    from prlp import LEVELS

    return {probability_column(level): proba[:, j] for j, level in enumerate(LEVELS)}


def validate(df: pd.DataFrame, kind: str, source: str | Path | None = None) -> pd.DataFrame:
    """Check a table against its schema and return it with columns in schema order and types.

    Extra columns are kept after the schema columns. Integer-valued float columns are cast.

    Args:
        df: The table.
        kind: ``"tracks"``, ``"features"``, ``"risk"`` or ``"manifest"``.
        source: File or stage the table came from, named in errors.

    Returns:
        The validated table (a new DataFrame).

    Raises:
        SchemaError: Empty table, missing column, wrong type, null in a non-nullable column,
            NaN/inf positions, duplicate keys, or (tracks, features) a time ``t`` that
            decreases along a track's frames. The message names the source and the column.
    """
    if kind not in SCHEMAS:
        raise ValueError(f"unknown table kind {kind!r}; expected one of {sorted(SCHEMAS)}")
    schema = SCHEMAS[kind]
    where = source if source is not None else f"{kind} table"
    if len(df) == 0:
        raise SchemaError(located(where, f"{kind} table is empty"))
    missing = [name for name in schema.names if name not in df.columns]
    if missing:
        raise SchemaError(located(where, f"missing column(s) {', '.join(missing)} in {kind} table"))
    out = pd.DataFrame(index=pd.RangeIndex(len(df)))
    for field in schema:
        col = df[field.name].reset_index(drop=True)
        out[field.name] = _coerce(col, field, where)
    for name in FINITE_COLUMNS[kind]:
        bad = ~np.isfinite(out[name].to_numpy(dtype=float))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise SchemaError(
                located(
                    where,
                    f"column {name} has {int(bad.sum())} NaN/inf value(s) (first at row {row})",
                )
            )
    keys = list(KEYS[kind])
    dup = out.duplicated(keys)
    if dup.any():
        first = out.loc[dup, keys].iloc[0].to_dict()
        raise SchemaError(located(where, f"duplicate key {keys} = {first} in {kind} table"))
    if kind in ORDERED_IN_TIME:
        _time_runs_forward(out, where, kind)
    extra = [c for c in df.columns if c not in schema.names]
    for name in extra:
        out[name] = df[name].reset_index(drop=True)
    return out


def _time_runs_forward(out: pd.DataFrame, where: str | Path, kind: str) -> None:
    """Refuse a track whose time ``t`` decreases while its ``frame`` increases."""
    order = out.sort_values(["track_id", "frame"], kind="stable")
    ids, t = order["track_id"].to_numpy(), order["t"].to_numpy(dtype=float)
    back = (ids[1:] == ids[:-1]) & (np.diff(t) < 0)
    if back.any():
        i = int(np.flatnonzero(back)[0])
        raise SchemaError(
            located(
                where,
                f"time runs backwards in track {ids[i]} of the {kind} table: frame "
                f"{int(order['frame'].iloc[i + 1])} has t {t[i + 1]:g} < {t[i]:g}",
            )
        )


def _coerce(col: pd.Series, field: pa.Field, where: str | Path) -> pd.Series:
    """Cast one column to its schema type, or raise a SchemaError naming it."""
    name = field.name
    if not field.nullable and col.isna().any():
        raise SchemaError(
            located(where, f"column {name} has {int(col.isna().sum())} missing (null/NaN) value(s)")
        )
    try:
        if pa.types.is_string(field.type):
            return col.astype(object).where(col.isna(), col.astype(str)).astype("string")
        if pa.types.is_integer(field.type):
            values = pd.to_numeric(col, errors="raise")
            if not np.all(np.equal(np.mod(values, 1), 0)):
                raise ValueError("non-integer values")
            return values.astype("int64")
        return pd.to_numeric(col, errors="raise").astype("float64")
    except (TypeError, ValueError) as exc:
        raise SchemaError(
            located(where, f"column {name} cannot be read as {field.type} ({exc})")
        ) from exc


def empty(kind: str) -> pd.DataFrame:
    """An empty DataFrame with the columns of ``kind`` (for stages that found nothing)."""
    return SCHEMAS[kind].empty_table().to_pandas()
