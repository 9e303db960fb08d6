"""The report's perception section: detection and tracking figures against labels.

It renders the JSON written by ``prlp perception evaluate -o metrics/perception.json`` in either
of its layouts:

* KITTI frames (``--kitti``): ``{"held_out", "max_range_m", "lidar"|"fusion": {"pooled",
  "frames"}}`` — one row per source (LiDAR alone, fused with the camera) with recall,
  precision, position RMSE, and a per-frame table;
* tracks (``--bag`` / ``--tracks``): ``{"tracks": {...}}`` — recall, precision, RMSE, MOTA and
  identity switches;

or a mapping of names to such documents (several evaluations in one file).
"""

from __future__ import annotations

import html
from typing import Any

METRICS_FILE = "perception.json"

#: Row figures of a pooled or tracks entry, in table order: (key, column heading).
_COLUMNS = (
    ("gt", "truth"),
    ("tp", "TP"),
    ("fp", "FP"),
    ("fn", "FN"),
    ("recall", "recall"),
    ("precision", "precision"),
    ("rmse", "RMSE (m)"),
    ("idsw", "ID switches"),
    ("mota", "MOTA"),
)

_SOURCES = ("lidar", "fusion")


def perception_html(data: Any) -> str:
    """HTML tables of a perception evaluation document (see the module docstring).

    Args:
        data: The parsed JSON document.

    Returns:
        The section body; a note when the document has no known layout.
    """
    if not isinstance(data, dict) or not data:
        return "<p class='meta'>No perception figures in this file.</p>"
    if _is_evaluation(data):
        return _evaluation_html("", data)
    parts = [_evaluation_html(str(name), doc) for name, doc in sorted(data.items())]
    parts = [p for p in parts if p]
    return "".join(parts) or "<p class='meta'>No perception figures in this file.</p>"


def _is_evaluation(doc: Any) -> bool:
    return isinstance(doc, dict) and any(k in doc for k in (*_SOURCES, "tracks"))


def _evaluation_html(name: str, doc: Any) -> str:
    if not _is_evaluation(doc):
        return ""
    parts = [f"<h3>{html.escape(name)}</h3>"] if name else []
    rows: list[tuple[str, dict[str, Any]]] = []
    for source in _SOURCES:
        entry = doc.get(source)
        if isinstance(entry, dict) and isinstance(entry.get("pooled"), dict):
            rows.append((source, entry["pooled"]))
    if isinstance(doc.get("tracks"), dict):
        rows.append(("tracks", doc["tracks"]))
    scope = []
    if "max_range_m" in doc:
        scope.append(f"pedestrians within {_fmt(doc['max_range_m'])} m")
    if "held_out" in doc:
        scope.append(
            "held-out classifier (refitted without each frame)"
            if doc["held_out"]
            else "shipped classifier"
        )
    if scope:
        parts.append(f"<p class='meta'>{html.escape('; '.join(scope))}</p>")
    columns = [(k, h) for k, h in _COLUMNS if any(k in r for _, r in rows)]
    table_rows = [[src, *[r.get(k) for k, _ in columns]] for src, r in rows]
    parts.append(_table(["source", *[h for _, h in columns]], table_rows))
    for source in _SOURCES:
        frames = doc.get(source, {}).get("frames") if isinstance(doc.get(source), dict) else None
        if frames:
            parts.append(
                f"<details><summary>{html.escape(source)}: per frame</summary>"
                + _table(
                    ["frame", "truth", "TP", "FP", "FN"],
                    [
                        [f.get("name", ""), f.get("gt"), f.get("tp"), f.get("fp"), f.get("fn")]
                        for f in frames
                    ],
                )
                + "</details>"
            )
    return "".join(parts)


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if value != value:  # NaN
            return "–"
        return f"{value:.0f}" if value.is_integer() else f"{value:.3f}"
    return html.escape(str(value))


def _table(header: list[str], rows: list[list[Any]]) -> str:
    head = "".join(
        f"<th{' class=k' if i == 0 else ''}>{html.escape(h)}</th>" for i, h in enumerate(header)
    )
    body = "".join(
        "<tr>"
        + "".join(f"<td{' class=k' if i == 0 else ''}>{_fmt(v)}</td>" for i, v in enumerate(row))
        + "</tr>"
        for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"
