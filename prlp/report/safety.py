"""The report's first section, written for a safety reviewer.

Per dataset, from the metrics files of the run (runtime view first, the paper view beside):

* the served trajectory model against constant velocity (ADE at ``t_pred``, ratio, fold
  spread when recorded);
* end-to-end risk accuracy and level-change accuracy of the model against constant velocity
  and persistence (keep the current level), with the per-horizon change accuracy and its
  bootstrap interval over scenes;
* Dangerous and Alert miss rates against the gate's limits, and the warning lead time before
  Dangerous onsets;
* the levels in plain words with their centroids (and whether every level's semantic guard
  held);
* the gate's decision with the challenger's and champion's numbers;
* the risk timeline of one pedestrian (paper Fig. 13) with true and predicted levels, drawn by
  :func:`prlp.report.timeline.plot_true_vs_predicted` from the evaluation's timeline table.

:func:`safety_html` returns the HTML fragment; :mod:`prlp.report.html` puts it first.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

__all__ = [
    "LEVEL_WORDS",
    "level_sentence",
    "level_words",
    "naming_problem",
    "safety_html",
    "timeline_figures",
]

LEVEL_WORDS: dict[str, str] = {
    "Dangerous": "on a collision course soon and close: act now",
    "Alert": "on a collision course soon but farther or approaching fast: be ready",
    "Jointly Safe": "close, but not on a collision course soon (slow, alongside)",
    "Independently Safe": "far or moving away: no interaction",
}
"""The four levels in plain words (the paper's section 3.2)."""


def level_words(name: str) -> str:
    """The plain words of a level name of ``clustering.json``.

    A second cluster the naming rule gave the same level is written ``"Alert #4"``: it is that
    level's (a second Alert cluster), not a cluster no level claims.
    """
    base, _, number = name.partition(" #")
    if base in LEVEL_WORDS:
        words = LEVEL_WORDS[base]
        return f"{words} (a second {base} cluster)" if number else words
    return "a cluster no level's semantic guard claims"


def _load(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _num(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return float("nan")
    return float(value)


def _f(value: Any, digits: int = 3) -> str:
    v = _num(value)
    return "n/a" if math.isnan(v) else f"{v:.{digits}f}"


def _row(cells: list[Any], head: bool = False) -> str:
    tag = "th" if head else "td"
    return (
        "<tr>"
        + "".join(
            f"<{tag}{' class=k' if i == 0 else ''}>{html.escape(str(c))}</{tag}>"
            for i, c in enumerate(cells)
        )
        + "</tr>"
    )


def _table(header: list[str], rows: list[list[Any]]) -> str:
    return "<table>" + _row(header, True) + "".join(_row(r) for r in rows) + "</table>"


def level_sentence(name: str, centroid: dict[str, Any]) -> str:
    """A level in plain words with its centroid: range, TTC and closing speed."""
    x, y = _num(centroid.get("x")), _num(centroid.get("y"))
    vx, vy, ttc = _num(centroid.get("vx")), _num(centroid.get("vy")), _num(centroid.get("ttc"))
    rng = math.hypot(x, y)
    closing = -(vx * x + vy * y) / rng if rng > 0 else float("nan")
    words = level_words(name)
    return (
        f"{words}. Typical state {rng:.1f} m away, TTC {ttc:.1f} s, closing at {closing:.1f} m/s."
    )


def _trajectory(entry: dict[str, Any]) -> str:
    t_pred = int(_num(entry.get("t_pred")) if entry.get("t_pred") else 5)
    horizons = entry.get("t_pred_study") or list(range(1, 9))
    if t_pred not in horizons:
        return ""
    i = horizons.index(t_pred)
    rows = []
    for view, block in (
        ("runtime", entry),
        *((k, v) for k, v in (entry.get("views") or {}).items()),
    ):
        ade = block.get("ade") or {}
        lstm, cv = ade.get("lstm", [None] * (i + 1)), ade.get("cv", [None] * (i + 1))
        a, b = (
            _num(lstm[i]) if len(lstm) > i else math.nan,
            _num(cv[i]) if len(cv) > i else math.nan,
        )
        ratio = a / b if b and not math.isnan(b) else math.nan
        spread = (block.get("ratio_at_t_pred") or {}) if isinstance(block, dict) else {}
        rows.append([view, _f(a), _f(b), _f(ratio), _f(spread.get("std")), block.get("served", "")])
    return f"<h4>Trajectory model vs constant velocity (ADE at T={t_pred}, m)</h4>" + _table(
        [
            "view",
            "LSTM",
            "constant velocity",
            "ratio (target ≤ 0.85)",
            "ratio std over folds",
            "served",
        ],
        rows,
    )


def _risk(entry: dict[str, Any], gate: dict[str, Any]) -> str:
    out = []
    views = [("runtime", entry), *((k, v) for k, v in (entry.get("views") or {}).items())]
    rows = []
    for view, block in views:
        if not isinstance(block, dict):
            continue
        base = block.get("baselines") or {}
        for name, scores in (
            ("model", block),
            ("constant velocity", base.get("cv") or {}),
            ("persistence", base.get("persistence") or {}),
            ("model, plain vote", block.get("plain_vote") or {}),
        ):
            if not scores:
                continue
            err = scores.get("error") or {}
            rows.append(
                [
                    view,
                    name,
                    _f(scores.get("accuracy")),
                    _f(scores.get("change_accuracy")),
                    _f(err.get("Dangerous")),
                    _f(err.get("Alert")),
                    _f(scores.get("false_warning")),
                    _f(scores.get("missed_warning")),
                ]
            )
    limits = (
        f" (gate: Dangerous &lt; {_f(gate.get('max_dangerous_error'), 2)}, Alert &lt; "
        f"{_f(gate.get('max_alert_error'), 2)}, false warnings &lt; "
        f"{_f(gate.get('max_false_warning'), 2)})"
        if gate
        else ""
    )
    out.append(
        f"<h4>End-to-end risk levels: model vs baselines{limits}</h4>"
        + _population(entry)
        + _table(
            [
                "view",
                "predictor",
                "accuracy",
                "level-change accuracy",
                "Dangerous miss rate",
                "Alert miss rate",
                "false warnings (safe called risky)",
                "missed warnings (risky called safe)",
            ],
            rows,
        )
    )
    per_k = entry.get("change_accuracy_per_horizon") or {}
    if per_k:
        ks = sorted({k for v in per_k.values() if isinstance(v, dict) for k in v}, key=int)
        krows = []
        for name, block in per_k.items():
            cells = [name]
            for k in ks:
                c = (block or {}).get(k) or {}
                ci = c.get("ci") or [None, None]
                cells.append(f"{_f(c.get('value'))} [{_f(ci[0])}, {_f(ci[1])}]")
            krows.append(cells)
        out.append(
            "<h4>Level-change accuracy per horizon (95 % bootstrap interval over scenes)</h4>"
            + _table(["predictor", *[f"k={k}" for k in ks]], krows)
        )
    out.append(_misses_by_horizon(entry))
    lead = entry.get("lead_time") or {}
    if lead:
        lrows = [
            [
                name,
                int(_num(v.get("n_onsets")) or 0) if isinstance(v, dict) else "",
                _f(v.get("warned"), 2),
                _f(v.get("mean_frames"), 1),
                _f(v.get("mean_s"), 2),
            ]
            for name, v in lead.items()
            if isinstance(v, dict)
        ]
        out.append(
            "<h4>Warning lead time before a true Dangerous onset</h4>"
            + _table(
                ["predictor", "onsets", "share warned", "mean frames ahead", "mean s ahead"], lrows
            )
        )
    return "".join(out)


def _population(entry: dict[str, Any]) -> str:
    """Which pedestrians the numbers score (``protocol.population``), as one sentence."""
    found = (entry.get("protocol") or {}).get("population") or {}
    if not found:
        return ""
    share = _num(found.get("kept_share"))
    kept = f" ({share:.0%} of the states a vehicle predicts)" if share == share else ""
    return f"<p>Scored population{kept}: {html.escape(str(found.get('rule', '')))}.</p>"


def _misses_by_horizon(entry: dict[str, Any]) -> str:
    """Dangerous/Alert miss rates per horizon, after the current state's own (horizon 0)."""
    per_k = entry.get("error_per_horizon") or {}
    if not per_k:
        return ""
    now = (entry.get("now") or {}).get("error") or {}
    ks = sorted({k for v in per_k.values() if isinstance(v, dict) for k in v}, key=int)
    rows = []
    for level in ("Dangerous", "Alert"):
        rows.append(["current state, no prediction", level, _f(now.get(level)), *[""] * len(ks)])
        for name, block in per_k.items():
            cells = [_f(((block or {}).get(k) or {}).get(level)) for k in ks]
            rows.append([name, level, "", *cells])
    return (
        "<h4>Miss rate of the risky levels per horizon (k = 0: the observed state classified "
        "as it is now)</h4>"
        + _operating_point(entry.get("operating_point") or {})
        + _table(["predictor", "level", "k=0", *[f"k={k}" for k in ks]], rows)
    )


def _operating_point(point: dict[str, Any]) -> str:
    """One sentence on how readily Φ_all warns (``risk.json`` ``operating_point``)."""
    if not point:
        return ""
    if not point.get("enabled"):
        return "<p>Levels by the plain one-vs-one vote of the SVM (the paper's).</p>"
    targets = point.get("targets") or {}
    return (
        "<p>Every predictor's levels come from the same classifier, whose vote is shifted "
        "towards Dangerous and Alert (the warning operating point), chosen in each fold on "
        "constant-velocity predictions of the training tracks only, for targets of "
        f"{_f(targets.get('max_dangerous_miss'))} (Dangerous) and "
        f"{_f(targets.get('max_alert_miss'))} (Alert) missed; "
        f"{point.get('folds_meeting_targets')} of {point.get('folds')} folds met them there. "
        "More warnings, fewer misses: accuracy above pays for it.</p>"
    )


def naming_problem(entry: Any) -> str:
    """Why a ``clustering.json`` entry's level names are not confirmed ("" when they are).

    The rule is the gate's (:meth:`prlp.metrics.ClusteringMetrics.names_confirmed`): a model
    whose names are not confirmed is never promoted, and the reports say why.
    """
    from prlp.errors import InputError
    from prlp.metrics import parse_clustering

    try:
        parsed = parse_clustering({"entry": entry}, lenient=True)["entry"]
    except InputError as exc:
        return f"The level names are not confirmed: the clustering entry is unreadable ({exc})"
    if parsed.names_confirmed():
        return ""
    if parsed.naming is None:
        return "The level names are not confirmed: the clustering entry has no naming verdict"
    if parsed.naming.missing:
        return f"No cluster satisfies the guard of: {', '.join(parsed.naming.missing)}"
    return (
        f"The level names are not confirmed (K={parsed.k}; the four levels must each name "
        "their own cluster): the gate refuses this model"
    )


def _levels(entry: dict[str, Any]) -> str:
    levels = entry.get("levels") or {}
    if not isinstance(levels, dict) or not levels:
        return ""
    rows = [
        [
            name,
            _f(c.get("x"), 1),
            _f(c.get("y"), 1),
            _f(c.get("vx"), 2),
            _f(c.get("vy"), 2),
            _f(c.get("ttc"), 2),
            level_sentence(name, c),
        ]
        for name, c in levels.items()
        if isinstance(c, dict)
    ]
    note = ""
    problem = naming_problem(entry)
    if problem:
        note = f"<p class='decision-reject'>{html.escape(problem)}</p>"
    stability = entry.get("stability")
    ari_block = stability.get("ari") if isinstance(stability, dict) else None
    ari = ari_block.get("mean") if isinstance(ari_block, dict) else None
    stab = (
        f"<p class='meta'>Stability: mean bootstrap ARI {_f(ari, 2)}</p>" if ari is not None else ""
    )
    return (
        "<h4>The risk levels in plain words (centroids: x, y in m; vx, vy in m/s; TTC in s)</h4>"
        + _table(["level", "x", "y", "vx", "vy", "TTC", "meaning"], rows)
        + note
        + stab
    )


def _gate(gate: dict[str, Any]) -> str:
    if not gate:
        return ""
    promoted = bool(gate.get("promote"))
    cls = "decision-promote" if promoted else "decision-reject"
    verdict = "promoted to champion" if promoted else "not promoted"
    rows = []
    for role, key in (("challenger", "candidate"), ("champion", "champion")):
        block = gate.get(key)
        if isinstance(block, dict):
            for ds, m in (block.get("datasets") or {}).items():
                rows.append(
                    [
                        role,
                        ds,
                        _f(m.get("accuracy")),
                        _f(m.get("dangerous_error")),
                        _f(m.get("alert_error")),
                        _f(m.get("false_warning")),
                        block.get("audit_id") or "",
                    ]
                )
    table = (
        _table(
            [
                "model",
                "dataset",
                "accuracy",
                "Dangerous miss",
                "Alert miss",
                "false warnings",
                "audit set",
            ],
            rows,
        )
        if rows
        else ""
    )
    return (
        f"<h4>Gate</h4><p class='{cls}'>{verdict}: {html.escape(str(gate.get('reason', '')))}</p>"
        + table
    )


def timeline_figures(plots_dir: Path, out_dir: Path) -> list[Path]:
    """Draw the Fig. 13 timeline of every dataset's ``plots/risk/<ds>/timeline.csv``."""
    import pandas as pd

    from prlp.report.timeline import plot_true_vs_predicted

    figures = []
    for csv in sorted(plots_dir.glob("risk/*/timeline.csv")) if plots_dir.is_dir() else []:
        table = pd.read_csv(csv)
        if table.empty or "level_true" not in table.columns:
            continue
        figures.append(plot_true_vs_predicted(table, out_dir / f"fig13_{csv.parent.name}.png"))
    return figures


_LIMIT_CHECKS = {
    "Dangerous miss rate < threshold": "max_dangerous_error",
    "Alert miss rate < threshold": "max_alert_error",
    "false-warning rate < threshold": "max_false_warning",
}
"""The gate's absolute checks (:mod:`prlp.registry.gate`) and the params they apply."""


def _limits_from_checks(gate: dict[str, Any]) -> dict[str, Any]:
    """The gate's limits as its recorded checks applied them (empty when none was made)."""
    limits = {}
    for check in gate.get("checks") or []:
        if isinstance(check, dict) and check.get("name") in _LIMIT_CHECKS:
            limits[_LIMIT_CHECKS[check["name"]]] = check.get("limit")
    return limits


def safety_html(metrics_dir: Path, gate_limits: dict[str, Any] | None = None) -> str:
    """The safety reviewer's section (HTML fragment) from the run's metrics files."""
    traj = _load(metrics_dir / "trajectory.json")
    risk = _load(metrics_dir / "risk.json")
    clus = _load(metrics_dir / "clustering.json")
    gate = _load(metrics_dir / "gate.json")
    limits = gate_limits or gate.get("limits") or _limits_from_checks(gate)
    parts = [_gate(gate)]
    for ds in sorted(set(traj) | set(risk) | set(clus)):
        parts.append(f"<h3>{html.escape(ds)}</h3>")
        if isinstance(traj.get(ds), dict):
            parts.append(_trajectory(traj[ds]))
        if isinstance(risk.get(ds), dict):
            parts.append(_risk(risk[ds], limits))
        if isinstance(clus.get(ds), dict):
            parts.append(_levels(clus[ds]))
    return "".join(parts)
