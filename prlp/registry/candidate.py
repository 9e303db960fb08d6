"""The files a candidate is registered from: its metrics, and whether they describe its predictor.

``prlp registry log --predictor-dir`` and the retrain flow register ``models/<ds>/predictor``
and gate it on the metrics folder beside it. :meth:`CandidateMetrics.load` reads that folder
once (leniently: the gate rejects bad numbers); :func:`check_same_model` refuses metrics made by
another model than the one being registered, and :func:`check_lineage` metrics (and a predictor
folder) that are not the files the run's ``dvc.lock`` recorded.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prlp.errors import InputError, located
from prlp.io import file_md5, read_json
from prlp.metrics import RiskMetrics, parse_risk, read_trajectory
from prlp.registry.tracking import tag_safe

__all__ = [
    "CandidateFiles",
    "CandidateMetrics",
    "check_lineage",
    "check_same_model",
    "dvc_dir_md5",
]


@dataclass(frozen=True)
class CandidateFiles:
    """Where a candidate's metrics live: ``risk.json`` and the step files beside it."""

    risk: Path
    clustering: Path
    trajectory: Path

    @classmethod
    def locate(cls, metrics: Path) -> CandidateFiles:
        """The files of a metrics folder, or of the folder of a ``risk.json`` path."""
        metrics = Path(metrics)
        folder = metrics if metrics.is_dir() else metrics.parent
        risk = folder / "risk.json" if metrics.is_dir() else metrics
        return cls(risk, folder / "clustering.json", folder / "trajectory.json")


@dataclass(frozen=True)
class CandidateMetrics:
    """A candidate's risk and clustering metrics, read once.

    Attributes:
        content: ``risk.json`` as read (what :func:`check_same_model` compares).
        risk: The same, parsed leniently per dataset.
        clustering: ``clustering.json`` content (None: absent, naming unconfirmed).
        files: Where they were read from (None when given in memory: nothing to check).
    """

    content: Mapping[str, Any]
    risk: dict[str, RiskMetrics]
    clustering: Mapping[str, Any] | None
    files: CandidateFiles | None

    @classmethod
    def load(
        cls, metrics: Mapping[str, Any] | Path, clustering: Mapping[str, Any] | None = None
    ) -> CandidateMetrics:
        """Read ``metrics`` (``risk.json`` content, its path, or the metrics folder).

        Args:
            metrics: The risk metrics, or where they are.
            clustering: ``clustering.json`` content (default: read beside a path).

        Raises:
            InputError: A file is missing, not JSON, or not an object.
        """
        if isinstance(metrics, Mapping):
            return cls(metrics, parse_risk(metrics, lenient=True), clustering, None)
        files = CandidateFiles.locate(Path(metrics))
        content = read_json(files.risk)
        risk = parse_risk(content, lenient=True) if isinstance(content, Mapping) else None
        if risk is None:
            raise InputError(located(files.risk, "not a JSON object of datasets"))
        if clustering is None and files.clustering.exists():
            read = read_json(files.clustering)
            clustering = read if isinstance(read, Mapping) else None
        return cls(content, risk, clustering, files)


def check_same_model(candidate: CandidateMetrics, predictor: Path, dataset: str | None) -> None:
    """Refuse metrics that describe another model than the predictor being registered.

    The horizon both record (``trajectory.json[ds].t_pred`` beside the metrics, ``predictor.json``
    ``t_pred``) must agree on every dataset: metrics of a run with another horizon are another
    model's, whatever their values. On ``dataset`` (the one whose predictor is registered),
    ``risk.json`` must also have scored what the predictor serves: the same trajectory model
    (``lstm``/``cv``: ``risk.trajectory: lstm|cv`` evaluates a model the study did not choose),
    the same Φ_all kernel and the same use of a warning operating point (what is recorded on
    both sides is compared). Metrics given in memory are not checked.
    """
    files = candidate.files
    config = predictor / "predictor.json"
    if files is None or not config.exists():
        return
    served = read_json(config)
    if files.trajectory.exists():
        for ds, entry in read_trajectory(files.trajectory, lenient=True).items():
            if entry.t_pred != served.get("t_pred"):
                raise InputError(
                    located(
                        files.trajectory,
                        f"{ds}: the metrics are for a {entry.t_pred}-frame horizon but {config} "
                        f"predicts {served.get('t_pred')} frames: metrics of another model",
                    )
                )
    if dataset is None:
        return
    scored = candidate.content.get(dataset)
    if not isinstance(scored, Mapping):
        raise InputError(located(files.risk, f"no entry for {dataset!r}, the registered model's"))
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
                    files.risk,
                    f"{dataset}: the end-to-end evaluation scored {what} {evaluated!r} but "
                    f"{predictor} serves {registered!r}: the gate would judge another model",
                )
            )


_LOCK_OUT = ".out."
"""Infix of the run's ``prlp.dvc.<stage>.out.<path>`` tags (:mod:`prlp.registry.tracking`)."""


def dvc_dir_md5(folder: Path) -> str:
    """The hash DVC 3 records for a directory output (``<md5>.dir`` in ``dvc.lock``).

    DVC hashes a directory as the md5 of the JSON list of its files (``{"md5", "relpath"}``,
    sorted by path, keys sorted), each file by the md5 of its bytes; computed here without
    importing DVC (``tests/test_registry_candidate.py`` checks it against ``dvc``'s own).
    ``.dvcignore`` is not applied: a file DVC would skip (a ``__pycache__``) is counted here and
    the folder is refused, never wrongly passed; a predictor folder holds no such file.
    """
    entries = [
        {
            "md5": file_md5(path),
            "relpath": path.relative_to(folder).as_posix(),
        }
        for path in folder.rglob("*")
        if path.is_file()
    ]
    entries.sort(key=lambda entry: entry["relpath"])
    listing = json.dumps(entries, sort_keys=True).encode("utf-8")
    return hashlib.md5(listing, usedforsecurity=False).hexdigest() + ".dir"


def _lock_names(path: Path) -> set[str]:
    """The paths a lock entry may know ``path`` by: as given (absolute) and with links resolved.

    Both count: an output that DVC links from its cache (``cache.type: symlink``) resolves into
    ``.dvc/cache``, and a project reached through a linked folder resolves elsewhere. Each is
    written as its tag key writes it (:func:`prlp.registry.tracking.tag_safe`).
    """
    return {tag_safe(Path(os.path.abspath(path)).as_posix()), tag_safe(path.resolve().as_posix())}


def _ends_with(name: str, recorded: str) -> bool:
    return name == recorded or name.endswith("/" + recorded)


def check_lineage(
    files: CandidateFiles | None, run_tags: Mapping[str, str], predictor: Path | None = None
) -> None:
    """Refuse gated files that are not the ones the run's ``dvc.lock`` recorded.

    The run's audit and recipe ids (which decide whether, and how, the champion is compared)
    come from the ``dvc.lock`` its lineage was read from; that lock also records the md5 of every
    stage output (tags ``prlp.dvc.<stage>.out.<path>``). The ``risk.json`` and
    ``clustering.json`` being gated and the ``predictor`` folder being registered must be such
    outputs: a recorded path the file's path ends with (as given or with its links resolved)
    must still hold what was recorded, and a file elsewhere (a copy) must hold what the lock
    recorded for an output of its name. Otherwise the numbers are not what the lineage
    describes, or the model registered is not the one they measured (a stale lock, another
    workspace's files, a hand edit, hand-made numbers or a swapped model since ``dvc repro``).
    Only a run without a lock (outside a DVC project), or a file of a name the lock records no
    output of, is not checked; metrics given in memory are refused when the run has a lock.

    Raises:
        InputError: A gated file or the predictor differs from what the run's lock recorded.
    """
    recorded = {
        key.split(_LOCK_OUT, 1)[1]: value
        for key, value in run_tags.items()
        if key.startswith("prlp.dvc.") and _LOCK_OUT in key
    }
    if not recorded:
        return
    if files is None:
        raise InputError(
            "the metrics were given in memory, but the run's dvc.lock records its outputs: "
            "gate the metrics folder it recorded, so its numbers can be checked"
        )
    checked = [(path, "file") for path in (files.risk, files.clustering)]
    if predictor is not None:
        checked.append((Path(predictor), "folder"))
    for path, kind in checked:
        if not (path.is_file() if kind == "file" else path.is_dir()):
            continue
        known_as = _lock_names(path)
        digests = {v for p, v in recorded.items() if any(_ends_with(n, p) for n in known_as)}
        where = "at its path"
        if not digests:  # a copy elsewhere: what the lock recorded for an output of its name
            digests = {v for p, v in recorded.items() if p.rsplit("/", 1)[-1] == path.name}
            where = f"for an output named {path.name}"
        if not digests:
            continue
        actual = file_md5(path) if kind == "file" else dvc_dir_md5(path)
        if actual not in digests:
            why = (
                "the run's audit and recipe ids describe other numbers"
                if kind == "file"
                else "the gated numbers measured another model"
            )
            raise InputError(
                located(
                    path,
                    f"not the {kind} the run's dvc.lock recorded {where} (md5 {actual}, "
                    f"recorded {', '.join(sorted(digests))}): {why}; run dvc repro and log the "
                    "retrain again",
                )
            )
