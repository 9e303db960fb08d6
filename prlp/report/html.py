"""A self-contained HTML run report (no CDN, figures inlined as base64 PNG).

The report reads what the pipeline already wrote — the DVC metrics JSON files and the PNG figures
in the plots folder — so it can be rebuilt for any run, and is logged to MLflow as one artifact.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prlp.io import atomic_path


@dataclass(frozen=True)
class ReportSection:
    """One section of the report: a title, the metrics file it tabulates, the figures it shows.

    Attributes:
        key: Anchor id.
        title: Heading shown in the report.
        metrics_file: Name of the metrics JSON in the metrics folder, or None.
        figure_words: A figure belongs to the section if its file name contains one of these.
        caption: One-line explanation under the heading (the paper's counterpart).
    """

    key: str
    title: str
    metrics_file: str | None
    figure_words: tuple[str, ...]
    caption: str


SECTIONS: tuple[ReportSection, ...] = (
    ReportSection(
        "safety",
        "For the safety reviewer",
        None,
        ("fig13",),
        "Runtime view first (causal inputs, scene-grouped folds; what the gate reads), the "
        "paper's view beside it: the trajectory model against constant velocity, the risk "
        "levels against persistence and constant velocity, the misses that matter, the "
        "levels in plain words, the gate's decision, one pedestrian's risk timeline "
        "(paper Fig. 13) with true and predicted levels.",
    ),
    ReportSection(
        "data",
        "Data summary",
        "stats.json",
        ("stats", "distribution"),
        "Tracks, points and rate per dataset (paper Table I) and feature distributions "
        "(paper Fig. 6).",
    ),
    ReportSection(
        "trajectory",
        "Trajectory prediction",
        "trajectory.json",
        ("trajectory", "ade", "fde"),
        "ADE/FDE of the LSTM against the constant-velocity baseline on the same "
        "scene-grouped folds (paper Fig. 7).",
    ),
    ReportSection(
        "clustering",
        "Risk-level discovery",
        "clustering.json",
        ("cluster", "aic", "bic", "silhouette", "kpca", "spectral", "feature_sets"),
        "Choice of K and method by AIC/BIC and silhouette (paper Figs. 8, 9) and the "
        "discovered levels in position, velocity and TTC (paper Figs. 11, 12).",
    ),
    ReportSection(
        "classifier",
        "Risk-level classifiers",
        "classifier.json",
        ("classifier", "svm"),
        "Cross-validated accuracy and prediction speed of kernel SVMs on S_all and on "
        "TTC (paper Tables II, III).",
    ),
    ReportSection(
        "risk",
        "Future risk-level sequences",
        "risk.json",
        ("confusion", "timeline", "risk"),
        "End-to-end accuracy of predicted risk sequences against the levels of the true "
        "future states, with baselines (paper Figs. 13, 14).",
    ),
    ReportSection(
        "perception",
        "Pedestrian perception",
        "perception.json",
        ("perception",),
        "Detection and tracking against labels: recall, precision, position RMSE and identity "
        "switches within range, per source (written by: prlp perception evaluate -o "
        "metrics/perception.json).",
    ),
    ReportSection(
        "gate",
        "Promotion gate",
        "gate.json",
        ("gate",),
        "Whether this run's model became champion, and why.",
    ),
)

_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;
max-width:1100px;color:#1d1d1f;line-height:1.45;padding:0 1rem}
h1{font-size:1.7rem;margin-bottom:.2rem}
h2{border-bottom:2px solid #e5e5ea;padding-bottom:.2rem;margin-top:2.2rem}
.caption{color:#555}.meta{color:#666;font-size:.9rem}
table{border-collapse:collapse;margin:.8rem 0;font-size:.88rem}
th,td{border:1px solid #d2d2d7;padding:.25rem .55rem;text-align:right}
th{background:#f5f5f7}td.k,th.k{text-align:left}
figure{display:inline-block;margin:.6rem .6rem .6rem 0;max-width:100%}
figure img{max-width:100%;border:1px solid #e5e5ea}
figcaption{font-size:.8rem;color:#666}
nav a{margin-right:1rem}
.decision-promote{color:#0a7d29;font-weight:600}.decision-reject{color:#b00020;font-weight:600}
"""


def build_report(
    metrics_dir: str | Path,
    plots_dir: str | Path,
    out: str | Path,
    *,
    title: str = "PRLP run report",
    meta: Mapping[str, str] | None = None,
    sections: Iterable[ReportSection] = SECTIONS,
    extra_figures: Iterable[str | Path] = (),
    gate_limits: Mapping[str, Any] | None = None,
) -> Path:
    """Write the HTML report.

    Args:
        metrics_dir: Folder holding the metrics JSON files (``trajectory.json`` ...).
        plots_dir: Folder searched recursively for PNG figures.
        out: Destination HTML file (written atomically).
        title: Page title.
        meta: Key/value lines shown under the title (run id, commit, datasets ...).
        sections: The sections to render, in order.
        extra_figures: More PNG files, placed after the plots folder's in their sections
            (e.g. the risk timelines of a ``prlp predict`` run).
        gate_limits: The gate's params (``max_dangerous_error``, ``max_alert_error``,
            ``max_false_warning``), shown beside the miss rates of the safety section.

    Returns:
        The report path.
    """
    from prlp.report.safety import timeline_figures

    metrics_dir, plots_dir, out = Path(metrics_dir), Path(plots_dir), Path(out)
    figures = timeline_figures(plots_dir, out.parent / "figures")
    figures += sorted(plots_dir.rglob("*.png")) if plots_dir.exists() else []
    figures += [Path(f) for f in extra_figures if Path(f) not in figures]
    used: set[Path] = set()
    body: list[str] = []
    sections = list(sections)
    for section in sections:
        mine = [f for f in figures if f not in used and _matches(f, section.figure_words)]
        used.update(mine)
        body.append(_section_html(section, metrics_dir, mine, gate_limits))
    rest = [f for f in figures if f not in used]
    if rest:
        body.append("<h2 id='other'>Other figures</h2>" + "".join(_figure(f) for f in rest))
    nav = " ".join(f"<a href='#{s.key}'>{html.escape(s.title)}</a>" for s in sections)
    meta_html = "".join(
        f"<div class='meta'><b>{html.escape(k)}</b>: {html.escape(str(v))}</div>"
        for k, v in (meta or {}).items()
    )
    page = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{meta_html}<nav>{nav}</nav>{''.join(body)}</body></html>"
    )
    with atomic_path(out) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out


def _matches(path: Path, words: tuple[str, ...]) -> bool:
    name = path.stem.lower()
    return any(w in name for w in words)


def _section_html(
    section: ReportSection,
    metrics_dir: Path,
    figures: list[Path],
    gate_limits: Mapping[str, Any] | None = None,
) -> str:
    parts = [
        f"<h2 id='{section.key}'>{html.escape(section.title)}</h2>",
        f"<p class='caption'>{html.escape(section.caption)}</p>",
    ]
    if section.key == "safety":
        from prlp.report.safety import safety_html

        parts.append(safety_html(metrics_dir, dict(gate_limits or {})))
        parts.extend(_figure(f) for f in figures)
        return "".join(parts)
    data = _load(metrics_dir / section.metrics_file) if section.metrics_file else None
    if data is None and not figures:
        parts.append("<p class='meta'>Not produced in this run.</p>")
    if data is not None:
        parts.append(_render_metrics(section.key, data))
    parts.extend(_figure(f) for f in figures)
    return "".join(parts)


def _load(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _figure(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    name = html.escape(path.stem.replace("_", " "))
    return (
        f"<figure><img alt='{name}' src='data:image/png;base64,{data}'>"
        f"<figcaption>{name}</figcaption></figure>"
    )


def _render_metrics(key: str, data: Any) -> str:
    """Tables for the known metrics layouts; a generic nested table otherwise."""
    if key == "data" and isinstance(data, dict) and "table_i" in data:
        return _stats_html(data)
    if key == "clustering" and isinstance(data, dict):
        return "".join(_clustering_html(ds, entry) for ds, entry in sorted(data.items()))
    if key == "trajectory" and isinstance(data, dict):
        return "".join(_trajectory_table(ds, entry) for ds, entry in sorted(data.items()))
    if key == "classifier" and isinstance(data, dict):
        return "".join(_classifier_table(ds, entry) for ds, entry in sorted(data.items()))
    if key == "risk" and isinstance(data, dict):
        return "".join(_risk_table(ds, entry) for ds, entry in sorted(data.items()))
    if key == "gate" and isinstance(data, dict):
        return _gate_html(data)
    if key == "perception":
        from prlp.report.perception import perception_html

        return perception_html(data)
    return _generic(data)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    return html.escape(str(value))


_STATS_COLUMNS = ("tracks", "points", "rate_fps", "scenes", "mean_track_s")


def _stats_html(data: dict[str, Any]) -> str:
    """Table I (ours, then the paper's for comparison) and the feature quantiles."""
    try:
        rows = [
            [ds, *[row.get(c, "") for c in _STATS_COLUMNS]]
            for ds, row in sorted(data["table_i"].items())
        ]
        rows += [
            [f"paper: {ds}", *[row.get(c, "") for c in _STATS_COLUMNS]]
            for ds, row in sorted(data.get("paper_table_i", {}).items())
        ]
        out = _table(
            ["dataset", "tracks", "points", "rate (fps)", "scenes", "mean track (s)"], rows
        )
        for ds, features in sorted(data.get("quantiles", {}).items()):
            names = list(next(iter(features.values()), {}))
            qrows = [[feat, *[q.get(n, "") for n in names]] for feat, q in features.items()]
            out += f"<h3>{html.escape(ds)}: feature quantiles</h3>" + _table(
                ["feature", *names], qrows
            )
        return out
    except (AttributeError, KeyError, TypeError, StopIteration):
        return _generic(data)


def _describe_level(name: str, c: dict[str, Any], mirrored: bool = False) -> str:
    """A sentence describing a level from its centroid (vehicle frame, x forward, y left).

    With mirror-canonical states (``mirror_symmetric``: y is folded to one side) the side of
    the road is not known, and the sentence says "to the side".
    """
    values = [c.get(k) for k in ("x", "y", "vx", "vy")]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "no centroid recorded"
    x, y, vx, vy = (float(v) for v in values if isinstance(v, int | float))
    dist = (x * x + y * y) ** 0.5
    closing = -(vx * x + vy * y) / dist if dist > 0 else 0.0
    side = "side" if mirrored else "left" if y > 0 else "right"
    where = f"{abs(x):.1f} m {'ahead' if x >= 0 else 'behind'}, {abs(y):.1f} m to the {side}"
    if closing > 0.1:
        motion = f"approaching at {closing:.1f} m/s"
    elif closing < -0.1:
        motion = f"moving away at {-closing:.1f} m/s"
    else:
        motion = "keeping its distance"
    share = c.get("share")
    head = f"{share:.0%} of the states; " if isinstance(share, int | float) else ""
    ttc = c.get("ttc")
    ttc_text = f", TTC {float(ttc):.1f} s" if isinstance(ttc, int | float) else ""
    return f"{head}typical state {where}, {motion}{ttc_text}"


def _clustering_html(ds: str, entry: Any) -> str:
    """K and method with the rule's reasons, then one row per level with its description."""
    if not isinstance(entry, dict):
        return f"<h3>{html.escape(ds)}</h3>" + _generic(entry)
    method = entry.get("method")
    silhouette = entry.get("silhouette", {})
    facts = [
        ["K (risk levels)", entry.get("k", "")],
        ["why this K", entry.get("k_reason", "")],
        ["method", method or ""],
        ["why this method", entry.get("method_reason", "")],
        ["silhouette", silhouette.get(method, "") if isinstance(silhouette, dict) else ""],
        ["states clustered", entry.get("n_states", "")],
    ]
    out = f"<h3>{html.escape(ds)}</h3>" + _table(["", ""], [f for f in facts if f[1] != ""])
    levels = entry.get("levels")
    if isinstance(levels, dict) and levels:
        first = next((v for v in levels.values() if isinstance(v, dict)), {})
        keys = [k for k in ("x", "y", "vx", "vy", "ttc") if k in first]
        rows = [
            [
                name,
                c.get("share", ""),
                *[c.get(k, "") for k in keys],
                _describe_level(name, c, entry.get("mirror_symmetric") is True),
            ]
            for name, c in levels.items()
            if isinstance(c, dict)
        ]
        out += _table(["level", "share", *keys, "description"], rows)
    return out


def _table(header: list[str], rows: list[list[Any]]) -> str:
    head = "".join(
        f"<th{' class=k' if i == 0 else ''}>{html.escape(h)}</th>" for i, h in enumerate(header)
    )
    body = "".join(
        "<tr>"
        + "".join(
            f"<td{' class=k' if i == 0 or isinstance(v, str) else ''}>{_fmt(v)}</td>"
            for i, v in enumerate(row)
        )
        + "</tr>"
        for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _trajectory_table(ds: str, entry: Any) -> str:
    try:
        ade, fde = entry["ade"], entry.get("fde", {})
        width = len(next(iter(ade.values())))
        horizons = entry.get("t_pred_study") or list(range(1, width + 1))
        if len(horizons) != width:  # the columns must be the horizons the values were taken at
            raise KeyError("t_pred_study")
        rows = [[f"ADE {m}", *ade[m]] for m in ade] + [[f"FDE {m}", *fde[m]] for m in fde]
        return f"<h3>{html.escape(ds)}</h3>" + _table(
            ["metric (m)", *[f"T={h}" for h in horizons]], rows
        )
    except (KeyError, TypeError, StopIteration):
        return f"<h3>{html.escape(ds)}</h3>" + _generic(entry)


def _classifier_table(ds: str, entry: Any) -> str:
    try:
        rows = [
            [
                f"Φ_{inputs} / {kernel}",
                vals["accuracy"],
                _spread(vals.get("folds")),
                len(vals["folds"]) if isinstance(vals.get("folds"), list) else "",
                vals.get("n_support", ""),
            ]
            for inputs, kernels in entry.items()
            if isinstance(kernels, dict)
            for kernel, vals in kernels.items()
            if isinstance(vals, dict) and "accuracy" in vals
        ]
        if not rows:
            raise KeyError("accuracy")
        return f"<h3>{html.escape(ds)}</h3>" + _table(
            ["inputs / kernel", "CV accuracy", "fold std", "folds", "support vectors"], rows
        )
    except (KeyError, TypeError, AttributeError):
        return f"<h3>{html.escape(ds)}</h3>" + _generic(entry)


def _spread(values: Any) -> Any:
    """Standard deviation of a list of fold values ("" when not a list of two or more numbers)."""
    if not isinstance(values, list) or len(values) < 2:
        return ""
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return ""
    mean = sum(values) / len(values)
    return (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5


def _risk_table(ds: str, entry: Any) -> str:
    try:
        labels, confusion = entry["labels"], entry["confusion"]
        rows = [[f"true {lab}", *row] for lab, row in zip(labels, confusion, strict=True)]
        errors = [[lab, entry["error"].get(lab, float("nan"))] for lab in labels]
        return (
            f"<h3>{html.escape(ds)}: accuracy {_fmt(entry['accuracy'])}</h3>"
            + _table(["", *[f"pred {lab}" for lab in labels]], rows)
            + _table(["level", "miss rate"], errors)
        )
    except (KeyError, TypeError, ValueError):
        return f"<h3>{html.escape(ds)}</h3>" + _generic(entry)


def _gate_html(data: dict[str, Any]) -> str:
    promoted = bool(data.get("promote"))
    cls = "decision-promote" if promoted else "decision-reject"
    verdict = "promoted to champion" if promoted else "not promoted"
    parts = [
        f"<p class='{cls}'>Decision: {verdict}</p>",
        f"<p>{html.escape(str(data.get('reason', '')))}</p>",
    ]
    checks = data.get("checks")
    if isinstance(checks, list) and checks and all(isinstance(c, dict) for c in checks):
        keys = ("dataset", "name", "value", "limit")
        rows = [
            [*(c.get(k, "") for k in keys), "ok" if c.get("passed") else "FAILED"] for c in checks
        ]
        parts.append(_table(["dataset", "check", "value", "limit", "result"], rows))
    rest = {k: v for k, v in data.items() if k not in ("checks", "reason")}
    parts.append(_generic(rest))
    return "".join(parts)


def _generic(data: Any) -> str:
    if isinstance(data, dict):
        rows = [
            [k, json.dumps(v) if isinstance(v, dict | list) else v] for k, v in sorted(data.items())
        ]
        return _table(["key", "value"], rows)
    return f"<pre>{html.escape(json.dumps(data, indent=2))}</pre>"
