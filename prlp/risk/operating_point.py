"""The warning operating point of Φ_all: how readily it says Dangerous or Alert.

The paper classifies by the SVM's one-vs-one vote, which weighs a missed Dangerous state like any
other error. A warning system does not: the gate asks for few missed Dangerous and Alert
states, and a false warning costs less. Two offsets added to the one-vs-one decision values move
the vote towards the risky levels:

* ``dangerous_bias``: added in favour of Dangerous on every pair that contains it (against Alert
  too);
* ``risky_bias``: added in favour of the risky level (Dangerous or Alert) on every pair of a risky
  and a safe level.

**Choice** (:func:`choose_operating_point`), made on training data only: the future states that
constant velocity predicts from the causal (runtime) histories of the *training* tracks, with the
true levels of the states they predict. Constant velocity needs no fitting, so the trajectory
error is out of sample; the levels and Φ_all were fitted on the same tracks, and unseen scenes
drift, so the miss rates on these states are optimistic (only the end-to-end evaluation's
held-out numbers are gated). Every offset pair of
:data:`BIASES` × :data:`BIASES` is scored; among those that cost at most ``max_accuracy_cost`` of
accuracy against the plain vote and warn of at most ``max_false_warning`` of the truly safe
states (below the gate's ``gate.max_false_warning``, as the miss-rate targets sit below its
limits), the most accurate one that meets both miss-rate targets wins; if none meets them, the
one closest to them (smallest ``max(miss / target)``). The plain vote is always allowed. Ties go
to the smaller offsets. The result records whether the targets were met on the training data;
whether they hold on unseen scenes is what the end-to-end evaluation measures.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from prlp.errors import InputError, located
from prlp.risk.fast_svm import _pairs, vote
from prlp.risk.scores import RISKY

if TYPE_CHECKING:
    import pandas as pd

DANGEROUS, ALERT = RISKY
BIASES: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
"""Offsets tried for each of the two biases (decision-value units of the standardised SVM)."""


@dataclass(frozen=True)
class OperatingPoint:
    """Offsets of the one-vs-one decision values and what they gave on the calibration states.

    Attributes:
        dangerous_bias: Offset in favour of Dangerous on every pair containing it.
        risky_bias: Offset in favour of a risky level on every risky-vs-safe pair.
        met: Both miss-rate targets were met on the calibration states.
        calibration: Accuracy, Dangerous/Alert miss rates and false-warning rate on the
            calibration states, with the plain vote's beside them, the targets and the number
            of states.
    """

    dangerous_bias: float = 0.0
    risky_bias: float = 0.0
    met: bool | None = None
    calibration: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """One line: the offsets and the calibration miss rates against the plain vote's."""
        c, nan = self.calibration, float("nan")
        if "miss" not in c:
            return "plain vote (nothing to calibrate on)"
        miss, plain = c["miss"], c["miss_plain_vote"]
        verdict = "targets met" if self.met else "targets NOT met within the accuracy budget"
        return (
            f"Dangerous bias {self.dangerous_bias:g}, risky bias {self.risky_bias:g}: "
            f"miss Dangerous {miss[DANGEROUS]:.3f} (plain vote {plain[DANGEROUS]:.3f}), "
            f"Alert {miss[ALERT]:.3f} ({plain[ALERT]:.3f}), accuracy {c['accuracy']:.3f} "
            f"({c['accuracy_plain_vote']:.3f}), false warnings {c.get('false_warning', nan):.3f} "
            f"({c.get('false_warning_plain_vote', nan):.3f}) on {c['n']:,} training predictions; "
            f"{verdict}"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON form (saved beside the classifier and in the metrics)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, content: Any, source: str | Path | None = None) -> OperatingPoint | None:
        """Inverse of :meth:`to_dict` (None stays None: the plain vote).

        Raises:
            InputError: Not a mapping, or a bias that is not a finite number >= 0 (a NaN or a
                negative offset would silently stop every Dangerous call).
        """
        if content is None:
            return None
        where = "operating_point"
        if not isinstance(content, dict):
            raise InputError(located(source, f"{where} must be a mapping, got {content!r}"))
        biases = []
        for key in ("dangerous_bias", "risky_bias"):
            value = content.get(key, 0.0)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not math.isfinite(value) or value < 0:
                raise InputError(
                    located(source, f"{where}.{key} must be a finite number >= 0, got {value!r}")
                )
            biases.append(float(value))
        calibration = content.get("calibration") or {}
        return cls(
            biases[0],
            biases[1],
            content.get("met"),
            dict(calibration) if isinstance(calibration, dict) else {},
        )


def pair_offsets(classes: np.ndarray, dangerous_bias: float, risky_bias: float) -> np.ndarray:
    """Offset of every one-vs-one pair ``(i, j)`` (positive favours class ``i``) of ``classes``."""
    names = [str(c) for c in classes]
    out = np.zeros(len(_pairs(len(names))))
    for p, (i, j) in enumerate(_pairs(len(names))):
        a, b = names[i], names[j]
        out[p] += dangerous_bias * ((a == DANGEROUS) - (b == DANGEROUS))
        out[p] += risky_bias * ((a in RISKY) - (b in RISKY))
    return out


class _Scored(NamedTuple):
    """One offset pair of the grid and what it gave on the calibration states."""

    dangerous_bias: float
    risky_bias: float
    accuracy: float
    miss: dict[str, float]
    worst: float  # max(miss / target) over the risky levels: <= 1 meets both targets
    false_warning: float  # share of truly safe states called Dangerous or Alert

    @property
    def size(self) -> float:
        return self.dangerous_bias + self.risky_bias


def _score(
    decision: np.ndarray, true: np.ndarray, classes: np.ndarray, bd: float, br: float,
    targets: dict[str, float],
) -> _Scored:  # fmt: skip
    pred = classes[vote(decision + pair_offsets(classes, bd, br), len(classes))]
    miss = {}
    for level in RISKY:
        mask = true == level
        miss[level] = float(np.mean(pred[mask] != level)) if mask.any() else 0.0
    worst = max(miss[level] / targets[level] for level in RISKY)
    safe = ~np.isin(true, RISKY)
    false_warning = float(np.mean(np.isin(pred[safe], RISKY))) if safe.any() else 0.0
    return _Scored(bd, br, float(np.mean(true == pred)), miss, worst, false_warning)


def choose_operating_point(
    decision: np.ndarray,
    true: np.ndarray,
    classes: np.ndarray,
    max_dangerous_miss: float,
    max_alert_miss: float,
    max_accuracy_cost: float,
    *,
    max_false_warning: float = 1.0,
) -> OperatingPoint:
    """The offsets of the module docstring's rule on calibration decision values.

    Args:
        decision: One-vs-one decision values of the calibration states (m, n_pairs), unbiased.
        true: Their true level names (m,).
        classes: The classifier's class names (the pair order of ``decision``).
        max_dangerous_miss: Target Dangerous miss rate.
        max_alert_miss: Target Alert miss rate.
        max_accuracy_cost: Largest accuracy loss against the plain vote allowed.
        max_false_warning: Largest share of truly safe states an allowed pair may call
            Dangerous or Alert (1 = no limit).

    Returns:
        The chosen :class:`OperatingPoint` (the plain vote when there is nothing to calibrate).
    """
    true = np.asarray(true).astype(str)
    classes = np.asarray(classes).astype(str)
    if len(true) == 0 or len(classes) < 2:
        return OperatingPoint(calibration={"n": len(true)})
    targets = {DANGEROUS: max_dangerous_miss, ALERT: max_alert_miss}
    scored = [_score(decision, true, classes, bd, br, targets) for bd in BIASES for br in BIASES]
    base = scored[0]  # (0, 0): the plain vote
    allowed = [
        s
        for s in scored
        if s is base
        or (
            s.accuracy >= base.accuracy - max_accuracy_cost - 1e-12
            and s.false_warning <= max_false_warning + 1e-12
        )
    ]
    feasible = [s for s in allowed if s.worst <= 1.0]
    if feasible:
        best = min(feasible, key=lambda s: (-s.accuracy, s.size))
    else:
        best = min(allowed, key=lambda s: (s.worst, -s.accuracy, s.size))
    calibration = {
        "states": "constant-velocity predictions from the runtime histories of the training tracks",
        "n": len(true),
        "accuracy": best.accuracy,
        "miss": best.miss,
        "false_warning": best.false_warning,
        "accuracy_plain_vote": base.accuracy,
        "miss_plain_vote": base.miss,
        "false_warning_plain_vote": base.false_warning,
        "targets": {
            "max_dangerous_miss": max_dangerous_miss,
            "max_alert_miss": max_alert_miss,
            "max_accuracy_cost": max_accuracy_cost,
            "max_false_warning": max_false_warning,
        },
    }
    return OperatingPoint(best.dangerous_bias, best.risky_bias, best.worst <= 1.0, calibration)


def calibration_states(
    table: pd.DataFrame, levels: np.ndarray, phi: Any, params: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity predicted states of ``table``'s tracks (runtime view) and their levels.

    Args:
        table: Features table (whole-track and causal columns) of the training tracks.
        levels: True level name of every row of ``table``.
        phi: The classifier being calibrated (the composed predictor needs one).
        params: All parameters (``trajectory.t_pred/min_obs/max_obs``, ``features``).

    Returns:
        Predicted ``x, y, vx, vy, ttc`` of every (origin, horizon) pair with a true future state
        (m, 5) and the true level of that future state (m,).
    """
    from prlp.history import infer_fps
    from prlp.predictor import RiskPredictor
    from prlp.trajectory import ConstantVelocityPredictor

    tp = params.trajectory
    data = table.reset_index(drop=True).copy()
    data["_calibration_level"] = np.asarray(levels).astype(str)
    model = ConstantVelocityPredictor(t_pred=tp.t_pred, fps=infer_fps(data))
    sp = RiskPredictor(
        model, phi, None, min_obs=tp.min_obs, max_obs=tp.max_obs,
        ttc_cap_s=params.features.ttc_cap_s, view="runtime", features=params.features,
    ).predict_states(data)  # fmt: skip
    valid = sp.target >= 0
    row_levels = sp.table["_calibration_level"].to_numpy().astype(str)
    return sp.states[valid].reshape(-1, 5), row_levels[sp.target[valid]]


def calibrate(phi: Any, table: pd.DataFrame, levels: np.ndarray, params: Any) -> OperatingPoint:
    """Choose Φ_all's operating point on ``table``'s tracks (``risk.operating_point``)."""
    op = params.risk.operating_point
    states, true = calibration_states(table, levels, phi, params)
    decision = phi.decision_function(states, biased=False) if len(states) else np.zeros((0, 1))
    return choose_operating_point(
        decision, true, phi.classes_, op.max_dangerous_miss, op.max_alert_miss,
        op.max_accuracy_cost, max_false_warning=op.max_false_warning,
    )  # fmt: skip


def summarise_points(points: list[OperatingPoint | None]) -> dict[str, Any]:
    """The operating points of the folds of an evaluation, for ``risk.json``.

    Returns:
        ``{"enabled": False}`` when no fold had one, else the offsets of every fold, how many
        folds met the targets on their training tracks, and the mean calibration miss rates
        and false-warning rate.
    """
    chosen = [p for p in points if p is not None]
    if not chosen:
        return {"enabled": False, "meaning": "the plain one-vs-one vote (the paper's)"}
    rates = {
        level: [p.calibration["miss"][level] for p in chosen if "miss" in p.calibration]
        for level in RISKY
    }
    miss = {level: float(np.mean(v)) if v else None for level, v in rates.items()}
    return {
        "enabled": True,
        "meaning": "offsets of Φ_all's vote towards Dangerous/Alert, chosen per fold on "
        "constant-velocity predictions of its training tracks (prlp.risk.operating_point)",
        "dangerous_bias": [p.dangerous_bias for p in chosen],
        "risky_bias": [p.risky_bias for p in chosen],
        "folds_meeting_targets": sum(bool(p.met) for p in chosen),
        "folds": len(chosen),
        "training_miss_mean": miss,
        "training_false_warning_mean": _mean(
            [p.calibration["false_warning"] for p in chosen if "false_warning" in p.calibration]
        ),
        "targets": chosen[0].calibration.get("targets"),
    }


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None
