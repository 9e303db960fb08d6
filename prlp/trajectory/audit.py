"""The served trajectory model a study chose (``trajectory.json``), read by training and scoring.

``prlp trajectory train --study`` serves that choice and ``prlp risk evaluate --study`` scores it,
so both read it here (the choice itself is :func:`prlp.trajectory.study.choose_served`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prlp.errors import InputError, located
from prlp.io import read_json


def served_audit(study: Path, dataset: str | None, t_pred: int) -> dict[str, Any]:
    """The served choice and its figures from a study metrics file.

    Raises:
        InputError: Not a study file, no served choice for ``dataset`` (None: the file's only
            dataset), or a study audited at another ``t_pred``.
    """
    data = read_json(study)
    if not isinstance(data, dict) or not data:
        raise InputError(located(study, "not a trajectory study metrics file"))
    if dataset is None:
        if len(data) != 1:
            raise InputError(located(study, f"holds {sorted(data)}: pass --dataset"))
        dataset = next(iter(data))
    entry = data.get(dataset)
    if not isinstance(entry, dict) or entry.get("served") not in ("lstm", "cv"):
        raise InputError(located(study, f"no served choice for dataset {dataset!r}"))
    if entry.get("t_pred") != t_pred:
        raise InputError(
            located(study, f"audited at t_pred={entry.get('t_pred')}, training t_pred={t_pred}")
        )
    return {"served": entry["served"], "dataset": dataset, **entry.get("selection", {})}
