"""What each night of the demo did and measured, read back from the project, and its printout.

:class:`NightSummary` is filled by :func:`flows.demo.collect.collect_night` from the nightly
flow's result, the tracks and features tables and the metrics files (runtime view);
:class:`DemoSummary` holds the nights and :func:`print_summary` prints them for a safety
reviewer: the trajectory model against constant velocity, the end-to-end risk accuracy against
persistence and constant velocity, level-change accuracy, Dangerous/Alert miss rates, warning
lead time, the levels in plain words with their centroids, and the gate's decision with the
numbers it compared (both nights side by side).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flows.demo.collect import as_number

__all__ = ["DemoSummary", "NightSummary", "describe_level", "print_summary"]


@dataclass
class NightSummary:
    """One night of the demo (one nightly flow run).

    Attributes:
        night: 1 or 2.
        new_bags: Bags landed that night.
        ingested: Bags the ingest perceived.
        quarantined: Quarantined bag name → reason.
        history_drives: Drives of the fleet history present (already tracks, not perceived).
        pedestrians: Pedestrian tracks in the tracks table.
        interacting: Tracks kept by the features stage (interacting with the ego vehicle).
        scored_share: Share of the 6.5 fps rows before the features stage's selection that
            the risk numbers score (``risk.json`` ``protocol.population.kept_share``).
        states: Feature states (6.5 fps) the models learned from.
        perceived_states: Of those, states from bags perceived by the real pipeline (every
            night's, not only tonight's).
        t_pred: Prediction horizon (frames).
        ade: ADE at ``t_pred`` per model (``lstm``, ``cv``, ``served``), runtime view (m).
        served: The trajectory model the predictor serves (``lstm`` or ``cv``).
        risk: Runtime-view end-to-end numbers per predictor (``model``, ``cv``,
            ``persistence``): ``accuracy``, ``change_accuracy``, ``dangerous_error``,
            ``alert_error``.
        lead_time: Warning lead time of the model (frames and s before a Dangerous onset).
        dangerous_by_horizon: The model's Dangerous miss rate per horizon, after that of the
            current observed state classified with no prediction (``("now", rate)`` first).
        operating_point: The evaluation's ``operating_point`` block (how readily Φ_all warns).
        plain_vote: The model's numbers by the plain vote (``risk.json`` ``plain_vote``).
        levels: Level name → centroid (``x, y, vx, vy, ttc``).
        naming_ok: Whether the level names are confirmed by the gate's rule
            (:meth:`prlp.metrics.ClusteringMetrics.names_confirmed`).
        naming_problem: Why they are not ("" when they are).
        unread: Metrics or tables that could not be read (file → error); the rest is shown.
        version: The new ``prlp-risk`` version.
        promoted: The gate's decision.
        reason: The gate's reason.
        checks: The gate's checks (dataset, name, value, limit, passed) as recorded.
        compared: The gate's numbers of the ``challenger`` and of the ``champion`` (None on
            the first night), each ``{dataset: {metric: value}}``, with their ``audit_id``.
        champion_before: The champion version before the night.
        champion: The champion version after it.
        run_id: MLflow run.
        report: The run report of the retrain.
        wall_s: Wall time of the night (s).
    """

    night: int
    new_bags: list[str] = field(default_factory=list)
    ingested: list[str] = field(default_factory=list)
    quarantined: dict[str, str] = field(default_factory=dict)
    history_drives: int = 0
    pedestrians: int = 0
    interacting: int = 0
    states: int = 0
    perceived_states: int = 0
    scored_share: float | None = None
    t_pred: int = 5
    ade: dict[str, float] = field(default_factory=dict)
    served: str = "?"
    risk: dict[str, dict[str, float]] = field(default_factory=dict)
    lead_time: dict[str, float] = field(default_factory=dict)
    dangerous_by_horizon: list[tuple[str, float]] = field(default_factory=list)
    operating_point: dict[str, Any] = field(default_factory=dict)
    plain_vote: dict[str, Any] = field(default_factory=dict)
    levels: dict[str, dict[str, float]] = field(default_factory=dict)
    naming_ok: bool | None = None
    naming_problem: str = ""
    unread: dict[str, str] = field(default_factory=dict)
    version: str | None = None
    promoted: bool = False
    reason: str = ""
    checks: list[Any] = field(default_factory=list)
    compared: dict[str, dict[str, Any]] = field(default_factory=dict)
    champion_before: str | None = None
    champion: str | None = None
    run_id: str = ""
    report: Path | None = None
    wall_s: float = 0.0


@dataclass
class DemoSummary:
    """The whole demo.

    Attributes:
        workspace: The demo project folder.
        dataset: ``bags`` (the synthetic fleet) or a public dataset.
        nights: The nights run.
        wall_s: Wall time of the demo (s).
        cpu_s: CPU time of the demo process and its children (s).
        stages: Wall time per stage line (s).
        tracking_uri: The MLflow store.
        prefect_home: The Prefect home of the ephemeral API.
        predicted: Input of ``prlp predict``; risk_table: its output; figures: its timelines.
        predict_model: The model URI it used.
        failed: What failed (a stage of the demo itself), None when the demo ran through.
    """

    workspace: Path
    dataset: str
    nights: list[NightSummary] = field(default_factory=list)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    stages: dict[str, float] = field(default_factory=dict)
    tracking_uri: str = ""
    prefect_home: Path | None = None
    predicted: Path | None = None
    risk_table: Path | None = None
    figures: list[Path] = field(default_factory=list)
    predict_model: str = ""
    failed: str | None = None

    @property
    def mlflow_ui(self) -> str:
        """The command that opens the MLflow UI on the demo's store."""
        return f"{_bin('mlflow')} ui --backend-store-uri {self.tracking_uri} --host 127.0.0.1"

    @property
    def prefect_ui(self) -> str:
        """The command that opens the Prefect UI on the demo's (ephemeral API) database."""
        return f"PREFECT_HOME={self.prefect_home} {_bin('prefect')} server start --host 127.0.0.1"


def _bin(name: str) -> str:
    path = Path(sys.executable).parent / name
    return str(path) if path.exists() else name


def describe_level(name: str, centroid: dict[str, float]) -> str:
    """One level in plain words with its centroid (range, TTC, closing speed)."""
    from prlp.report.safety import level_words

    words = level_words(name)
    x, y = centroid.get("x", float("nan")), centroid.get("y", float("nan"))
    ttc = centroid.get("ttc", float("nan"))
    rng = math.hypot(x, y)
    vx, vy = centroid.get("vx", float("nan")), centroid.get("vy", float("nan"))
    closing = -(vx * x + vy * y) / rng if rng > 0 else float("nan")
    return (
        f"{words} — centroid {rng:.1f} m away (x {x:.1f}, y {y:.1f}), TTC {ttc:.1f} s, "
        f"closing at {closing:.1f} m/s"
    )


def _scored(share: float | None) -> str:
    if share is None or share != share:
        return ""
    return (
        f"; the risk numbers score these interacting pedestrians, chosen with their whole track "
        f"as in the paper: {share:.0%} of the states a vehicle predicts"
    )


def _f(value: float, digits: int = 3, unit: str = "") -> str:
    return "n/a" if value is None or value != value else f"{value:.{digits}f}{unit}"


def _night_rows(n: NightSummary) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    bags = f"{len(n.ingested)} new bags perceived by the ingest"
    if n.quarantined:
        why = "; ".join(f"{k}: {v.split(': ')[-1][:60]}" for k, v in n.quarantined.items())
        bags += f", {len(n.quarantined)} quarantined ({why})"
    if n.history_drives:
        bags += f"; fleet history: {n.history_drives} earlier drives already as tracks"
    rows.append(("data", bags))
    if n.unread:
        from rich.markup import escape

        for what, error in n.unread.items():
            rows.append(("not read", f"[red]{escape(what)}: {escape(error[:200])}[/]"))
    share = (
        f", {n.perceived_states} from bags perceived by the pipeline (all nights)"
        if n.perceived_states
        else ""
    )
    rows.append(
        (
            "pedestrians",
            f"{n.pedestrians} tracks, {n.interacting} interacting with the ego vehicle, "
            f"{n.states} states at 6.5 fps{share}{_scored(n.scored_share)}",
        )
    )
    lstm, cv = n.ade.get("lstm", float("nan")), n.ade.get("cv", float("nan"))
    ratio = lstm / cv if cv and cv == cv else float("nan")
    rows.append(
        (
            f"trajectory ADE@{n.t_pred} (runtime)",
            f"LSTM {_f(lstm, unit=' m')} vs constant velocity {_f(cv, unit=' m')} "
            f"(ratio {_f(ratio)}; target ≤ 0.85); served: {n.served}",
        )
    )
    model, cv_r = n.risk.get("model", {}), n.risk.get("cv", {})
    pers = n.risk.get("persistence", {})
    for key, label in (
        ("accuracy", "end-to-end accuracy"),
        ("change_accuracy", "level-change acc."),
    ):
        rows.append(
            (
                label,
                f"model {_f(model.get(key, float('nan')))} · constant velocity "
                f"{_f(cv_r.get(key, float('nan')))} · persistence "
                f"{_f(pers.get(key, float('nan')))}",
            )
        )
    for key, label, check in (
        ("dangerous_error", "Dangerous miss rate", "Dangerous miss rate < threshold"),
        ("alert_error", "Alert miss rate", "Alert miss rate < threshold"),
    ):
        rows.append(
            (
                label,
                f"model {_f(model.get(key, float('nan')))} (gate < {_gate_limit(n, check)}) · "
                "constant velocity "
                f"{_f(cv_r.get(key, float('nan')))} · persistence "
                f"{_f(pers.get(key, float('nan')))}",
            )
        )
    if n.dangerous_by_horizon:
        rows.append(
            (
                "Dangerous miss by horizon",
                " · ".join(f"{k} {_f(v)}" for k, v in n.dangerous_by_horizon)
                + " (now = the observed state classified, no prediction)",
            )
        )
    for key, label, meaning in (
        (
            "false_warning",
            "false warnings",
            "safe states called Dangerous/Alert (gate < "
            f"{_gate_limit(n, 'false-warning rate < threshold')}): ",
        ),
        (
            "missed_warning",
            "missed warnings",
            "Dangerous/Alert states called safe (no warning at all): ",
        ),
    ):
        rows.append(
            (
                label,
                meaning
                + " · ".join(
                    f"{name} {_f(block.get(key, float('nan')))}"
                    for name, block in (
                        ("model", model),
                        ("constant velocity", cv_r),
                        ("persistence", pers),
                    )
                ),
            )
        )
    point = n.operating_point
    if point.get("enabled"):
        plain = n.plain_vote
        error = plain.get("error") or {}
        rows.append(
            (
                "warning operating point",
                "every predictor's levels come from one SVM whose vote leans towards "
                f"Dangerous/Alert, chosen per fold on constant-velocity predictions of the "
                f"training tracks (targets met there in {point.get('folds_meeting_targets')} of "
                f"{point.get('folds')} folds); the model by the plain vote: accuracy "
                f"{_f(as_number(plain.get('accuracy')))}, Dangerous miss "
                f"{_f(as_number(error.get('Dangerous')))}, Alert miss "
                f"{_f(as_number(error.get('Alert')))}, "
                f"false warnings {_f(as_number(plain.get('false_warning')))}",
            )
        )
    if n.lead_time:
        rows.append(
            (
                "warning lead time",
                f"Dangerous onsets warned {_f(n.lead_time.get('warned', float('nan')), 2)}; "
                f"mean {_f(n.lead_time.get('mean_frames', float('nan')), 1)} frames "
                f"({_f(n.lead_time.get('mean_s', float('nan')), 2)} s) ahead "
                f"of {int(n.lead_time.get('n_onsets', 0) or 0)} onsets",
            )
        )
    verdict = "[green]promoted[/]" if n.promoted else "[red]not promoted[/]"
    rows.append(("gate", f"prlp-risk v{n.version} {verdict}: {n.reason}"))
    for role, block in n.compared.items():
        numbers = block.get("datasets") or {}
        for ds, m in numbers.items():
            if not isinstance(m, dict):
                continue
            text = ", ".join(
                f"{k} {_f(as_number(v))}"
                for k, v in sorted(m.items())
                if isinstance(v, int | float) and not isinstance(v, bool)
            )
            audit = block.get("audit_id")
            naming = m.get("naming_ok")
            text += "" if naming is None else f", levels named {'ok' if naming else 'NOT ok'}"
            label = f"  {role}" + (f" ({ds})" if len(numbers) > 1 else "")
            rows.append((label, text + (f" (audit set {audit})" if audit else "")))
    for check in n.checks:
        rows.append(("  check", _check_text(check)))
    before = f"v{n.champion_before}" if n.champion_before else "none"
    after = f"v{n.champion}" if n.champion else "none"
    rows.append(("champion", f"{before} → {after}"))
    rows.append(("night wall time", f"{n.wall_s:.0f} s"))
    return rows


def _gate_limit(n: NightSummary, name: str) -> str:
    """The limit of the gate's check ``name`` as recorded for the night ("?" when not made)."""
    for check in n.checks:
        if isinstance(check, dict) and check.get("name") == name:
            return _f(as_number(check.get("limit")), 2)
    return "?"


def _check_text(check: Any) -> str:
    if isinstance(check, dict):
        ok = check.get("ok", check.get("passed"))
        mark = "[green]ok[/]" if ok else "[red]FAILED[/]" if ok is not None else ""
        parts = [str(check.get("name", check.get("check", "")))]
        for key in ("dataset", "value", "challenger", "champion", "threshold", "limit"):
            if key in check and check[key] is not None:
                value = check[key]
                parts.append(f"{key} {value:.3f}" if isinstance(value, float) else f"{key} {value}")
        return f"{mark} " + ", ".join(p for p in parts if p)
    return str(check)


def print_summary(summary: DemoSummary, console: Any) -> None:
    """The demo's closing summary (rich): every night, the levels, the commands to open UIs."""
    from rich.table import Table

    for n in summary.nights:
        table = Table(title=f"prlp demo · night {n.night} ({summary.dataset})", show_header=False)
        table.add_column(style="bold")
        table.add_column()
        for key, value in _night_rows(n):
            table.add_row(key, value)
        console.print(table)
    last = summary.nights[-1] if summary.nights else None
    if last is not None and last.levels:
        table = Table(title="risk levels (last night), in plain words", show_header=False)
        table.add_column(style="bold")
        table.add_column()
        for name, centroid in last.levels.items():
            table.add_row(name, describe_level(name, centroid))
        if last.naming_problem:
            table.add_row("naming", f"[red]{last.naming_problem}[/]")
        console.print(table)
    if summary.figures:
        console.print(
            f"[bold]prlp predict:[/] {summary.predict_model}"
            + (
                ""
                if summary.predict_model.startswith("models:/")
                else " (not promoted: no champion)"
            )
            + f" on {summary.predicted} → "
            f"{summary.risk_table}, {len(summary.figures)} risk timelines in "
            f"{summary.figures[0].parent}",
            soft_wrap=True,
            highlight=False,
        )
    console.print(
        f"[bold]wall time:[/] {summary.wall_s:.0f} s ({summary.wall_s / 60:.1f} min); "
        f"CPU time {summary.cpu_s:.0f} s",
        highlight=False,
    )
    if summary.failed:
        console.print(f"[red bold]demo failed:[/] {summary.failed}", highlight=False)
    for what, text in (
        ("HTML report", str(last.report) if last is not None and last.report else "-"),
        ("MLflow UI", summary.mlflow_ui),
        ("Prefect UI", summary.prefect_ui),
    ):
        console.print(f"[bold]{what}:[/]", text, soft_wrap=True, highlight=False)
