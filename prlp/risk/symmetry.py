"""The state embedding every risk model reads: the paper's state, optionally mirror-canonical.

Risk does not depend on which side of the vehicle's path a pedestrian is: mirroring a state
left/right (``y → -y``, ``vy → -vy``) leaves its range ``hypot(x, y)``, its closing speed
``-v·p/|p|`` and its TTC unchanged. The raw state ``[x, y, vx, vy, ttc]`` is not invariant, so
KMeans can spend clusters on the two mirror images of one risk pattern (on a symmetric fleet it
splits "crossing from the left" from "crossing from the right") and the split between them is
arbitrary, hence unstable under resampling.

**Mirror-canonical state** (``risk.clustering.mirror_symmetric: true``): every state is mapped to
its mirror image on the left side,

* ``y → |y|`` (lateral offset from the path, m);
* ``vy → s·vy`` with ``s = sign(y)`` (``s = +1`` at ``y = 0``): lateral velocity, positive *away*
  from the path, negative toward it;
* ``x, vx, ttc`` unchanged.

The map is idempotent (canonical states map to themselves) and a mirrored pair of states maps to
the same canonical state, so every model fed through :func:`embed_states` gives a mirrored pair
the same level. It is applied in exactly two objects, which carry the flag in their saved form:
:class:`prlp.risk.level_model.LevelModel` / :func:`prlp.risk.levels.discover_levels` (clustering,
level centroids, naming, alignment, stability) and :class:`prlp.risk.classifier.LevelClassifier`
(SVM training, CV, prediction and serving through :class:`prlp.predictor.RiskPredictor`). Callers
always pass raw states; the paper's setting is ``false`` (raw states).

**Default off, measured**: on KITTI, VCI-DUT and the demo's synthetic fleet (K = 4 KPCA-KMC) the
switch removes the left/right split, but KMeans spends the freed cluster on another split of the
safe states (toward vs away from the path, near vs far) rather than on a second low-TTC cluster,
so the naming verdict does not change (KITTI still lacks Dangerous, DUT and the fleet Alert) and
the bootstrap ARI moves within its resampling spread. End to end, accuracy drops by under a
point while level-change accuracy rises, but on different level definitions: not a clear win.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def mirror_canonical(states: np.ndarray, columns: Sequence[str]) -> np.ndarray:
    """Map states to their left-side mirror image (``y → |y|``, ``vy → sign(y)·vy``).

    Args:
        states: (n, d) states whose columns are named by ``columns``.
        columns: Column names (a subset of ``x, y, vx, vy, ttc``).

    Returns:
        A new (n, d) float array; unchanged when ``y`` is not among the columns and ``vy`` is
        not either (TTC, ``x`` and ``vx`` are mirror invariant).

    Raises:
        ValueError: ``vy`` without ``y`` (its side cannot be known).
    """
    out = np.array(states, dtype=float, copy=True)
    names = list(columns)
    if "y" not in names:
        if "vy" in names:
            raise ValueError(f"mirror-canonical states need y beside vy (columns {names})")
        return out
    iy = names.index("y")
    side = np.where(out[:, iy] < 0, -1.0, 1.0)
    out[:, iy] = np.abs(out[:, iy])
    if "vy" in names:
        iv = names.index("vy")
        out[:, iv] = side * out[:, iv]
    return out


def embed_states(states: np.ndarray, columns: Sequence[str], mirror: bool) -> np.ndarray:
    """The states a risk model reads: mirror-canonical when ``mirror``, else as given (float).

    Args:
        states: (n, d) raw states.
        columns: Their column names.
        mirror: ``risk.clustering.mirror_symmetric`` of the model.
    """
    if mirror:
        return mirror_canonical(states, columns)
    return np.asarray(states, dtype=float)
