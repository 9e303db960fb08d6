"""The files a candidate is registered from: its metrics, and whether they describe its predictor.

``prlp registry log --predictor-dir`` and the retrain flow register ``models/<ds>/predictor``
and gate it on the metrics folder beside it. These readers are the gate's view of that folder
(lenient: the gate rejects bad numbers), and :func:`check_same_model` refuses metrics that were
made by another model than the one being registered.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from prlp.errors import InputError, located
from prlp.io import read_json
from prlp.metrics import RiskMetrics, parse_risk, read_risk, read_trajectory

__all__ = ["check_lineage", "check_same_model", "clustering_metrics", "risk_metrics"]


def risk_metrics(metrics: Mapping[str, Any] | Path) -> dict[str, RiskMetrics]:
    """The candidate's risk metrics, given or read (leniently: the gate rejects bad numbers)."""
    if isinstance(metrics, Mapping):
        return parse_risk(metrics, lenient=True)
    path = Path(metrics)
    return read_risk(path / "risk.json" if path.is_dir() else path, lenient=True)


def clustering_metrics(metrics: Path) -> Mapping[str, Any] | None:
    """``clustering.json`` beside a risk metrics path (None when absent: naming unconfirmed)."""
    path = (metrics if metrics.is_dir() else metrics.parent) / "clustering.json"
    if not path.exists():
        return None
    try:
        content = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(located(path, f"cannot read the clustering metrics ({exc})")) from exc
    return content if isinstance(content, dict) else None


def check_same_model(metrics: Path, predictor: Path, dataset: str | None = None) -> None:
    """Refuse metrics that describe another model than the predictor being registered.

    The horizon both record (``trajectory.json[ds].t_pred`` beside the metrics, ``predictor.json``
    ``t_pred``) must agree on every dataset: metrics of a run with another horizon are another
    model's, whatever their values. On ``dataset`` (the one whose predictor is registered),
    ``risk.json`` must also have scored what the predictor serves: the same trajectory model
    (``lstm``/``cv``: ``risk.trajectory: lstm|cv`` evaluates a model the study did not choose),
    the same Φ_all kernel and the same use of a warning operating point (what is recorded on
    both sides is compared).
    """
    folder = metrics if metrics.is_dir() else metrics.parent
    study = folder / "trajectory.json"
    config = predictor / "predictor.json"
    if not config.exists():
        return
    served = read_json(config)
    if study.exists():
        for ds, entry in read_trajectory(study, lenient=True).items():
            if entry.t_pred != served.get("t_pred"):
                raise InputError(
                    located(
                        study,
                        f"{ds}: the metrics are for a {entry.t_pred}-frame horizon but {config} "
                        f"predicts {served.get('t_pred')} frames: metrics of another model",
                    )
                )
    risk_file = folder / "risk.json" if metrics.is_dir() else metrics
    if dataset is None or not risk_file.is_file():
        return
    content = read_json(risk_file)
    scored = content.get(dataset) if isinstance(content, Mapping) else None
    if not isinstance(scored, Mapping):
        raise InputError(located(risk_file, f"no entry for {dataset!r}, the registered model's"))
    phi_file = predictor / "phi_all.json"
    phi = read_json(phi_file) if phi_file.exists() else {}
    op = scored.get("operating_point")
    pairs = [
        ("trajectory model", scored.get("trajectory"), served.get("trajectory")),
        ("Φ_all kernel", scored.get("kernel"), phi.get("kernel")),
        (
            "warning operating point",
            op.get("enabled") if isinstance(op, Mapping) else None,
            (phi.get("operating_point") is not None) if phi else None,
        ),
    ]
    for what, evaluated, registered in pairs:
        if evaluated is not None and registered is not None and evaluated != registered:
            raise InputError(
                located(
                    risk_file,
                    f"{dataset}: the end-to-end evaluation scored {what} {evaluated!r} but "
                    f"{predictor} serves {registered!r}: the gate would judge another model",
                )
            )


_LOCK_OUT = ".out."
"""Infix of the run's ``prlp.dvc.<stage>.out.<path>`` tags (:mod:`prlp.registry.tracking`)."""


def check_lineage(metrics: Path, run_tags: Mapping[str, str]) -> None:
    """Refuse gated metrics files that are not the ones the run's ``dvc.lock`` recorded.

    The run's audit and recipe ids (which decide whether, and how, the champion is compared)
    come from the ``dvc.lock`` its lineage was read from; that lock also records the md5 of every
    stage output (tags ``prlp.dvc.<stage>.out.<path>``). When it recorded the ``risk.json`` or
    ``clustering.json`` being gated (a recorded path the file's path ends with), the file must
    still be that one: otherwise the numbers are not what the lineage describes (a stale lock,
    another workspace's metrics, a hand edit since ``dvc repro``). Files the lock does not know
    (metrics outside a DVC project) are not checked.

    Raises:
        InputError: A gated file differs from what the run's lock recorded.
    """
    folder = metrics if metrics.is_dir() else metrics.parent
    gated = [metrics] if metrics.is_file() else [folder / "risk.json"]
    gated.append(folder / "clustering.json")
    recorded = {
        key.split(_LOCK_OUT, 1)[1]: value
        for key, value in run_tags.items()
        if key.startswith("prlp.dvc.") and _LOCK_OUT in key
    }
    for path in gated:
        if not path.is_file():
            continue
        text = path.resolve().as_posix()
        digests = {v for p, v in recorded.items() if text == p or text.endswith("/" + p)}
        if not digests:
            continue
        actual = hashlib.md5(path.read_bytes(), usedforsecurity=False).hexdigest()
        if actual not in digests:
            raise InputError(
                located(
                    path,
                    f"not the file the run's dvc.lock recorded (md5 {actual}, recorded "
                    f"{', '.join(sorted(digests))}): the run's audit and recipe ids describe "
                    "other numbers; run dvc repro and log the retrain again",
                )
            )
