"""The one evaluation protocol: cross-validation groups, grouped repeated folds, fold summaries.

Used by the ADE study, the SVM cross-validation, the end-to-end risk evaluation and the gate, so
that every score in the metrics comes from the same kind of split.

* :func:`scene_groups` gives one group label per row of a tracks / features / windows table.
  ``group_by="scene"`` (the default everywhere) keeps the rows that share an ego vehicle's
  motion together: a KITTI sequence, a bag's scene, and for VCI one clip seen from one ego
  vehicle (``<clip>/veh<id>``), where the ego scenes of one clip that share a pedestrian
  (the same ``p<id>`` seen by several ego vehicles) are merged into one group (connected
  components), so a pedestrian never sits in a training and a test fold at once.
  ``group_by="track"`` groups by pedestrian track (the track id without the ``#k`` suffix the
  features stage gives the pieces of a track split at a gap).
* :func:`grouped_folds` yields seeded k-fold splits over those groups, ``repeats`` times with
  reshuffled groups; each group goes whole to one fold; folds are balanced in rows.
* :func:`fold_summary` turns per-fold values into ``{"mean", "std", "min", "max", "values"}``
  (the per-fold spread the metrics report beside pooled figures).

Example::

    groups = scene_groups(features, params.trajectory.group_by)
    for fold in grouped_folds(groups, params.trajectory.folds, params.trajectory.repeats, seed):
        train, test = features.iloc[fold.train], features.iloc[fold.test]
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

from prlp.errors import InputError, SchemaError

GroupBy = Literal["scene", "track"]
GROUP_BY: tuple[str, ...] = ("scene", "track")

# VCI track ids: <dataset>:<clip>:v<vehicle>:p<pedestrian> (prlp.datasets.vci).
_VCI_TRACK = re.compile(r"^(?P<head>.+):v[^:]+:(?P<ped>p[^:#]+)$")

__all__ = ["GROUP_BY", "Fold", "fold_summary", "grouped_folds", "pedestrian_id", "scene_groups"]


@dataclass(frozen=True)
class Fold:
    """One train/test split of :func:`grouped_folds`.

    Attributes:
        repeat: Repeat number, 0-based.
        fold: Fold number within the repeat, 0-based.
        train: Row indices (integer positions) of the training rows.
        test: Row indices of the test rows.
    """

    repeat: int
    fold: int
    train: np.ndarray
    test: np.ndarray


def pedestrian_id(track_id: str) -> str:
    """The pedestrian behind a track id: the id without ``#k`` and, for VCI, without ``:v<veh>``.

    ``vci-dut:clip_1:v3:p7#1`` → ``vci-dut:clip_1:p7``; ``kitti:0001:4`` → ``kitti:0001:4``.
    """
    base = str(track_id).split("#", 1)[0]
    match = _VCI_TRACK.match(base)
    return f"{match['head']}:{match['ped']}" if match else base


def scene_groups(table: pd.DataFrame, group_by: str = "scene") -> np.ndarray:
    """One cross-validation group label per row of ``table``.

    Args:
        table: Rows with ``track_id`` and, for ``group_by="scene"``, ``scene`` (``dataset``
            is used when present, so equal scene names of two datasets stay apart).
        group_by: ``scene`` (default: see the module docstring) or ``track``.

    Returns:
        An object array of ``len(table)`` string labels. Scene labels are
        ``<dataset>|<first scene of the merged group>``; track labels the track id without
        its ``#k`` suffix.

    Raises:
        SchemaError: A needed column is missing.
        InputError: ``group_by`` is not one of :data:`GROUP_BY`.
    """
    if group_by not in GROUP_BY:
        raise InputError(f"group_by must be one of {', '.join(GROUP_BY)}, got {group_by!r}")
    needed = ("track_id",) if group_by == "track" else ("track_id", "scene")
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise SchemaError(f"table lacks column(s) {', '.join(missing)} needed to group by scene")
    tracks = table["track_id"].astype(str).to_numpy()
    if group_by == "track":
        base = pd.Series(tracks).str.split("#", n=1).str[0].to_numpy()
        return base.astype(object)
    dataset = (
        table["dataset"].astype(str).to_numpy()
        if "dataset" in table.columns
        else np.full(len(table), "", dtype=object)
    )
    scenes = pd.Series(dataset, dtype=object) + "|" + table["scene"].astype(str).to_numpy()
    pairs = pd.DataFrame({"scene": scenes.to_numpy(), "track": tracks}).drop_duplicates()
    pairs["ped"] = [pedestrian_id(t) for t in pairs["track"]]
    label = _merged_scenes(pairs["scene"].to_numpy(), pairs["ped"].to_numpy())
    return scenes.map(label).to_numpy().astype(object)


def _merged_scenes(scenes: np.ndarray, peds: np.ndarray) -> dict[str, str]:
    """Union-find over scenes linked by a shared pedestrian → scene → smallest scene of its set."""
    parent: dict[str, str] = {s: s for s in scenes}

    def find(s: str) -> str:
        while parent[s] != s:
            parent[s] = parent[parent[s]]
            s = parent[s]
        return s

    first_scene: dict[str, str] = {}
    for scene, ped in zip(scenes, peds, strict=True):
        other = first_scene.setdefault(ped, scene)
        a, b = find(scene), find(other)
        if a != b:
            parent[max(a, b)] = min(a, b)
    return {s: find(s) for s in parent}


def grouped_folds(groups: np.ndarray, folds: int, repeats: int, seed: int) -> Iterator[Fold]:
    """Seeded k-fold splits that never split a group, repeated with reshuffled groups.

    In each repeat the groups are taken in a seeded random order, each to the fold with the
    fewest rows so far (ties: the lowest fold number), so folds are balanced in rows. The same
    ``(groups, folds, repeats, seed)`` always give the same folds.

    Args:
        groups: Group label of each row (e.g. from :func:`scene_groups`).
        folds: Number of folds k (>= 2).
        repeats: Number of repeats (>= 1), each with a different shuffle.
        seed: Seed of the shuffles (``params.yaml`` ``seed``).

    Yields:
        ``Fold(repeat, fold, train, test)`` with sorted integer row indices.

    Raises:
        InputError: Fewer groups than folds, or ``folds < 2`` / ``repeats < 1``.
    """
    if folds < 2 or repeats < 1:
        raise InputError(f"need folds >= 2 and repeats >= 1, got folds={folds}, repeats={repeats}")
    labels = np.asarray(groups).astype(str)
    unique, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
    if len(unique) < folds:
        raise InputError(
            f"only {len(unique)} group(s) to split into {folds} folds; lower the folds or "
            "group by track"
        )
    rng = np.random.default_rng(seed)
    for rep in range(repeats):
        order = rng.permutation(len(unique))
        fold_of = np.empty(len(unique), dtype=np.int64)
        load = np.zeros(folds, dtype=np.int64)
        for g in order:
            k = int(np.argmin(load))
            fold_of[g] = k
            load[k] += counts[g]
        row_fold = fold_of[inverse]
        for k in range(folds):
            yield Fold(rep, k, np.flatnonzero(row_fold != k), np.flatnonzero(row_fold == k))


def fold_summary(values: Iterable[Any]) -> dict[str, Any]:
    """Mean and spread of per-fold values.

    Non-finite and ``None`` values are kept in ``values`` (as ``None``) but left out of the
    statistics; ``std`` is the sample standard deviation (``ddof=1``; 0 for one value).

    Args:
        values: One number per fold (and repeat).

    Returns:
        ``{"mean", "std", "min", "max", "values"}``; the statistics are None when no value is
        finite.
    """
    raw = [None if v is None or not math.isfinite(float(v)) else float(v) for v in values]
    ok = np.array([v for v in raw if v is not None], dtype=float)
    if len(ok) == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "values": raw}
    return {
        "mean": float(ok.mean()),
        "std": float(ok.std(ddof=1)) if len(ok) > 1 else 0.0,
        "min": float(ok.min()),
        "max": float(ok.max()),
        "values": raw,
    }
