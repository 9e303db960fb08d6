"""The pedestrian-vs-other decision on plausible clusters: fitted JSON model or hand-set rules."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from prlp.config import LidarParams
from prlp.perception.features import Clusters

if TYPE_CHECKING:
    from prlp.perception.classifier import PedestrianModel


CUT_HEADROOM_M = 0.1
"""A cluster whose top is within this of the highest beam's height is cut by the field of view."""


@dataclass(frozen=True)
class Candidates:
    """Pedestrian candidates of one scan (base frame).

    Attributes:
        xy: ``(K, 2)`` estimated body centres on the ground (m).
        score: ``(K,)`` confidence in [0, 1].
        cluster: ``(K,)`` cluster label of each candidate (index into :class:`LidarScan` labels).
    """

    xy: np.ndarray
    score: np.ndarray
    cluster: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


def min_points(range_m: np.ndarray, at_10m: float) -> np.ndarray:
    """Minimum point count of a pedestrian cluster at ``range_m`` (falls with range², floor 3)."""
    return np.maximum(3.0, at_10m * (10.0 / np.maximum(range_m, 1.0)) ** 2)


def decide(
    clusters: Clusters, params: LidarParams, max_range: float
) -> tuple[Candidates, Candidates]:
    """The pedestrian decision on the plausible clusters.

    ``params.decision == "model"``: the JSON logistic model (:mod:`prlp.perception.classifier`,
    ``params.classifier`` or the shipped file) gives each cluster a probability; a cluster
    with at least ``params.min_cluster_points`` points is a candidate at or above the model's
    threshold, its top ``ped_min_height_m``–``ped_max_height_m`` above the ground (below
    ``ped_max_cut_top_m`` when the highest beam cuts it) and its width across the ray at least
    ``ped_min_width_m`` (unless a nearer obstacle hides one of its flanks: ``occluded``), a
    *partial* candidate (kept for the camera to confirm) at or above
    ``params.partial_threshold``. ``"rules"``: the hand-set size/shape limits of
    :func:`rule_decision`.

    Returns:
        ``(candidates, partial)``.
    """
    if len(clusters) == 0:
        return no_candidates(), no_candidates()
    model = None
    if params.decision != "rules":
        from prlp.perception.classifier import load

        model = load(params.classifier)
    return decide_with(clusters, params, max_range, model)


def decide_with(
    clusters: Clusters, params: LidarParams, max_range: float, model: PedestrianModel | None
) -> tuple[Candidates, Candidates]:
    """:func:`decide` with the given model (None = the hand-set rules)."""
    if len(clusters) == 0:
        return no_candidates(), no_candidates()
    col = clusters.columns
    in_range = np.hypot(clusters.centre[:, 0], clusters.centre[:, 1]) <= max_range
    if model is None:
        is_strong, is_partial, score = rule_decision(clusters, params)
    else:
        score = model.probability(col)
        # Physical envelope on top of the model: a whole body is 1.0-2.1 m tall and at least
        # 0.25 m wide across the ray (by default); a lower, narrower or partial one may still
        # be rescued by a camera box (partial).
        enough = col["count"] >= params.min_cluster_points
        body = (col["top"] >= params.ped_min_height_m) & (col["top"] <= params.ped_max_height_m)
        # A partly hidden body (a nearer obstacle beside it) may show less than a whole width.
        body &= (col["width"] >= params.ped_min_width_m) | (col["occluded"] > 0)
        # A cluster up to the highest beam is cut by the field of view: it is at least as tall
        # as it looks. At or above ped_max_cut_top_m that is taller than nearly any person (a
        # pole near a 64-beam sensor, cut at +2 deg, otherwise looks 2.0 m tall).
        cut = col["headroom"] <= CUT_HEADROOM_M
        body &= ~(cut & (col["top"] >= params.ped_max_cut_top_m))
        is_strong = enough & body & (score >= model.threshold)
        is_partial = ~is_strong & (score >= params.partial_threshold)
    is_strong &= in_range
    is_partial &= in_range
    return (
        Candidates(clusters.centre[is_strong], score[is_strong], clusters.ids[is_strong]),
        Candidates(clusters.centre[is_partial], score[is_partial], clusters.ids[is_partial]),
    )


def rule_decision(
    clusters: Clusters, params: LidarParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand-set limits (the detector before the fitted model): ``(strong, partial, score)``.

    A pedestrian's top is ``ped_min_height_m``–``ped_max_height_m`` above ground, its bottom at
    most ``ped_max_bottom_m``, its vertical extent at least ``ped_min_vertical_extent_m``, its
    width across the ray ``ped_min_width_m``–``ped_max_width_m``, its depth σ at most
    ``ped_max_depth_std_m``, its thickness at least ``ped_min_thickness_m`` when it is at least
    ``ped_flat_test_width_m`` wide, and it has ``min_points_at_10m`` × (10 m / r)² points.
    """
    c = clusters.columns
    top, bottom, cnt, width = c["top"], c["bottom"], c["count"], c["width"]
    expected = min_points(c["range"], params.min_points_at_10m)
    strong = (
        (cnt >= expected)
        & (top >= params.ped_min_height_m)
        & (top <= params.ped_max_height_m)
        & (bottom <= params.ped_max_bottom_m)
        & (top - bottom >= params.ped_min_vertical_extent_m)
    )
    shallow = c["depth_std"] <= params.ped_max_depth_std_m
    curved = (c["thickness"] >= params.ped_min_thickness_m) | (width < params.ped_flat_test_width_m)
    narrow = (width <= params.ped_max_width_m) & curved & (top <= params.ped_max_height_m)
    is_strong = strong & (width >= params.ped_min_width_m) & narrow & shallow
    is_partial = ~is_strong & (width >= 0.5 * params.ped_min_width_m) & narrow & shallow
    shape = 1.0 - np.clip(np.abs(top - 1.7) / 1.0, 0.0, 0.8)
    score = np.clip(shape * np.sqrt(np.minimum(1.0, cnt / (3.0 * expected))), 0.05, 1.0)
    return is_strong, is_partial, np.where(is_strong, score, 0.5 * score)


def no_candidates() -> Candidates:
    """No candidates (an empty :class:`Candidates`)."""
    return Candidates(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int32))
