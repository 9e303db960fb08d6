"""The versioned reference level definition: build it, read it, align a re-clustering to it.

A definition (format :data:`DEFINITION_FORMAT`) holds the centroids, names and scaler of one
clustering; it travels with the model in the registry, and every later clustering is aligned to it
(:func:`align_to`, Hungarian matching on centroids) so that a level keeps its name across runs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from prlp.config import NamingParams
from prlp.errors import InputError, located
from prlp.risk.naming import STATE_COLUMNS, Alignment, align
from prlp.risk.symmetry import embed_states

if TYPE_CHECKING:
    from prlp.risk.level_model import Clusterer

DEFINITION_FORMAT = "prlp.levels/1"
"""Format tag of a reference level definition (:func:`level_definition`)."""


def level_definition(
    clusterer: Clusterer,
    centroids: np.ndarray,
    names: list[str],
    method: str,
    rule: str,
    dataset: str | None = None,
    *,
    mirror_symmetric: bool = False,
) -> dict[str, Any]:
    """A versioned, JSON-able reference level definition.

    ``version`` is a content hash (sha256 of the centroids, names and scaler), so two definitions
    with the same levels carry the same version and a re-clustering aligned to it can say which
    definition it follows.

    Args:
        clusterer: The fitted S_all clusterer (for its scaler).
        centroids: (K, 5) member means of ``x, y, vx, vy, ttc``.
        names: Level name of every cluster.
        method: Clustering method.
        rule: The naming rule in words.
        dataset: Dataset the levels were learned on.
        mirror_symmetric: The states (and centroids) are mirror-canonical
            (:mod:`prlp.risk.symmetry`).

    Returns:
        ``{"format", "version", "dataset", "features", "state_columns", "mirror_symmetric",
        "k", "method", "centroids", "names", "scaler": {"mean", "scale"}, "rule"}``.
    """
    core: dict[str, Any] = {
        "state_columns": list(STATE_COLUMNS),
        "features": list(getattr(clusterer, "feature_names_", STATE_COLUMNS)),
        "k": len(names),
        "method": method,
        "centroids": np.round(np.asarray(centroids, dtype=float), 9).tolist(),
        "names": list(names),
        "scaler": {
            "mean": np.round(clusterer.scaler_.mean_, 9).tolist(),
            "scale": np.round(clusterer.scaler_.scale_, 9).tolist(),
        },
    }
    if mirror_symmetric:  # hashed only when set: raw definitions keep their earlier versions
        core["mirror_symmetric"] = True
    digest = hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]
    return {
        "format": DEFINITION_FORMAT,
        "version": digest,
        "dataset": dataset,
        **core,
        "mirror_symmetric": bool(mirror_symmetric),
        "rule": rule,
    }


def read_definition(content: dict[str, Any], source: str | Path | None = None) -> dict[str, Any]:
    """The reference level definition inside a ``clusters.json`` or a definition file.

    Args:
        content: Parsed JSON: a definition (``format`` = :data:`DEFINITION_FORMAT`) or a
            ``clusters.json`` holding one under ``definition`` (older files: built from their
            ``centroids``/``cluster_names``/``scale``).
        source: File name for error messages.

    Raises:
        InputError: Neither form.
    """
    if content.get("format") == DEFINITION_FORMAT:
        return content
    if isinstance(content.get("definition"), dict):
        return content["definition"]
    try:
        return {
            "format": DEFINITION_FORMAT,
            "version": None,
            "k": len(content["cluster_names"]["all"]),
            "method": content.get("method"),
            "centroids": content["centroids"]["all"],
            "names": content["cluster_names"]["all"],
            "scaler": {"mean": None, "scale": content["scale"]},
        }
    except (KeyError, TypeError) as exc:
        raise InputError(located(source, "not a level definition or clusters.json")) from exc


def align_to(
    centroids: np.ndarray,
    reference: dict[str, Any],
    mirror: bool,
    naming: NamingParams | None = None,
) -> Alignment:
    """Align centroids to a reference level definition in a common state frame.

    Both sides are compared in the mirror-canonical frame when either is mirror-canonical
    (centroids of a raw clustering mapped to their left-side image), else raw; the names are the
    reference's (:func:`prlp.risk.naming.align`).

    Args:
        centroids: (K, 5) new centroids (mirror-canonical when ``mirror``).
        reference: A level definition (:func:`read_definition`).
        mirror: The new centroids are mirror-canonical.
        naming: Naming thresholds for unmatched clusters.
    """
    ref = np.asarray(reference["centroids"], dtype=float)
    new = np.asarray(centroids, dtype=float)
    if mirror or bool(reference.get("mirror_symmetric", False)):
        ref = embed_states(ref, STATE_COLUMNS, True)
        new = embed_states(new, STATE_COLUMNS, True)
    scale = reference.get("scaler", {}).get("scale")
    usable = scale is not None and len(scale) == ref.shape[1]
    std = np.asarray(scale, dtype=float) if usable else None
    return align(new, ref, list(reference["names"]), std, naming)
