"""Read one night of the demo back from the project into its :class:`NightSummary`.

:func:`collect_night` takes the gate's decision from the nightly flow's result, then reads the
registry's champion, the tracks and features tables and the metrics files (through
:mod:`prlp.metrics`), each on its own: one that cannot be read is named, the rest still shown.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flows.demo.summary import NightSummary

__all__ = ["as_number", "collect_night"]


def as_number(value: Any) -> float:
    """``value`` as a float; NaN when it is missing or not a number."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        return float("nan")
    return out


def _risk_numbers(entry: Any) -> dict[str, float]:
    if not isinstance(entry, dict):
        return {}
    error = entry.get("error") or {}
    return {
        "accuracy": as_number(entry.get("accuracy")),
        "change_accuracy": as_number(entry.get("change_accuracy")),
        "dangerous_error": as_number(error.get("Dangerous")),
        "alert_error": as_number(error.get("Alert")),
        "false_warning": as_number(entry.get("false_warning")),
        "missed_warning": as_number(entry.get("missed_warning")),
    }


def collect_night(night: NightSummary, root: Path, dataset: str, result: Any) -> None:
    """Fill ``night`` from the nightly flow's ``result`` and the project's tables and metrics.

    The gate's decision is taken first, from the flow's result; every table and metrics file is
    then read on its own, and one that cannot be read is recorded in ``night.unread`` (the
    summary says so) while the others are still shown.
    """
    _collect_gate(night, result)
    for what, read in (
        ("the registry's champion", _collect_champion),
        ("tables", _collect_tables),
        ("metrics/trajectory.json", _collect_trajectory),
        ("metrics/risk.json", _collect_risk),
        ("metrics/clustering.json", _collect_clustering),
    ):
        try:
            read(night, root, dataset)
        except Exception as exc:
            night.unread[what] = f"{type(exc).__name__}: {exc}"


def _collect_gate(night: NightSummary, result: Any) -> None:
    ingest = result.ingest
    night.ingested = list(getattr(ingest, "ingested", []))
    night.quarantined = dict(getattr(ingest, "quarantined", {}))
    retrain = result.retrain
    night.run_id, night.version = retrain.run_id, retrain.version
    night.promoted, night.reason = bool(retrain.promoted), retrain.reason
    gate = getattr(retrain, "gate", {}) or {}
    night.checks = list(gate.get("checks", []))
    for role, key in (("challenger", "candidate"), ("champion", "champion")):
        block = gate.get(key)
        if isinstance(block, dict):
            night.compared[role] = dict(block)
    report = getattr(retrain, "report", None)
    night.report = Path(report) if report else None


def _collect_champion(night: NightSummary, root: Path, dataset: str) -> None:
    from prlp.registry.client import make_client
    from prlp.registry.promotion import version_by_alias

    champion = version_by_alias(make_client(), "prlp-risk", "champion")
    night.champion = champion.version if champion is not None else None


def _collect_tables(night: NightSummary, root: Path, dataset: str) -> None:
    import pandas as pd

    tracks = pd.read_parquet(root / "data" / "interim" / dataset / "tracks.parquet")
    features = pd.read_parquet(root / "data" / "processed" / dataset / "features.parquet")
    night.pedestrians = int(tracks["track_id"].nunique())
    night.interacting = int(features["track_id"].nunique())
    night.states = len(features)
    if dataset == "bags":
        history = features["scene"].astype(str).str.startswith("history_")
        night.perceived_states = int((~history).sum())


def _collect_trajectory(night: NightSummary, root: Path, dataset: str) -> None:
    from prlp.metrics import read_trajectory

    traj = read_trajectory(root / "metrics" / "trajectory.json").get(dataset)
    if traj is not None:
        night.t_pred = traj.t_pred
        night.ade = {m: as_number(traj.at("ade", m)) for m in traj.ade}
        night.served = str(traj.raw.get("served", "?"))


def _collect_risk(night: NightSummary, root: Path, dataset: str) -> None:
    from prlp.metrics import read_risk

    risk = read_risk(root / "metrics" / "risk.json").get(dataset)
    if risk is None:
        return
    raw = dict(risk.raw)
    night.risk = {"model": _risk_numbers(raw)}
    for name, entry in (raw.get("baselines") or {}).items():
        night.risk[str(name)] = _risk_numbers(entry)
    lead = (raw.get("lead_time") or {}).get("model") or {}
    night.lead_time = {k: as_number(v) for k, v in lead.items() if not isinstance(v, dict)}
    night.operating_point = dict(raw.get("operating_point") or {})
    share = ((raw.get("protocol") or {}).get("population") or {}).get("kept_share")
    night.scored_share = as_number(share) if share is not None else None
    night.plain_vote = dict(raw.get("plain_vote") or {})
    now = ((raw.get("now") or {}).get("error") or {}).get("Dangerous")
    per_k = (raw.get("error_per_horizon") or {}).get("model") or {}
    night.dangerous_by_horizon = [("now", as_number(now))] + [
        (f"k={k}", as_number((rates or {}).get("Dangerous")))
        for k, rates in sorted(per_k.items(), key=lambda kv: int(kv[0]))
    ]


def _collect_clustering(night: NightSummary, root: Path, dataset: str) -> None:
    from prlp.metrics import read_clustering
    from prlp.report.safety import naming_problem

    clus = read_clustering(root / "metrics" / "clustering.json").get(dataset)
    if clus is None:
        return
    night.levels = {
        str(k): {c: as_number(x) for c, x in v.items()} if isinstance(v, dict) else {}
        for k, v in clus.levels.items()
    }
    night.naming_ok = clus.names_confirmed()
    night.naming_problem = naming_problem(dict(clus.raw))
