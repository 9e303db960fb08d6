"""The gate's inputs: the numbers of one model per dataset, read from its metrics files.

:class:`GateMetrics` holds, for every dataset a candidate (or champion) reports, its runtime-view
accuracy, Dangerous/Alert miss rates and false-warning rate, the best baseline numbers on the same
frames and the naming verdict (:func:`naming_ok`), plus the ids of the audit set and the recipe they
come from; it round-trips through the ``prlp.gate.metrics`` tag. Anything absent, not a JSON number
or out of range reads as NaN here, and :func:`prlp.registry.gate.decide` refuses it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from prlp.errors import InputError
from prlp.metrics import ALERT, DANGEROUS, RiskMetrics, parse_clustering, parse_risk

_NUMBERS = ("accuracy", "dangerous_error", "alert_error")
_CANDIDATE_NUMBERS = (*_NUMBERS, "false_warning")
"""What a candidate must report; a champion recorded before the false-warning rule lacks it."""
_BASELINE_NUMBERS = ("baseline_accuracy", "baseline_dangerous_error", "baseline_alert_error")
_RECORDED = _CANDIDATE_NUMBERS + _BASELINE_NUMBERS
_SUPPORT = ("dangerous_states", "alert_states")
"""How many true Dangerous/Alert states the miss rates were measured on (recorded when known)."""
_BASELINES = ("cv", "persistence")
"""The baselines of ``metrics/risk.json`` (constant velocity, persistence)."""


@dataclass(frozen=True)
class DatasetMetrics:
    """The numbers the gate reads for one dataset (NaN where the source lacked them).

    Attributes:
        accuracy: Overall end-to-end accuracy (share).
        dangerous_error: Share of true Dangerous states predicted as another level.
        alert_error: Same for Alert.
        false_warning: Share of truly safe states predicted Dangerous or Alert (a warning that
            cries wolf); NaN when absent.
        false_warning_recorded: False only for numbers recorded (as a champion's tag) before
            the gate read false warnings: the key is absent, so there is nothing to compare
            against. A key that is present must hold a valid share.
        naming_ok: ``clustering.json[ds]["naming"]["ok"]`` (None when absent).
        baseline_accuracy: Best accuracy of the baselines on the same frames (NaN: none).
        baseline_dangerous_error: Lowest Dangerous miss rate of the baselines (NaN: none).
        baseline_alert_error: Lowest Alert miss rate of the baselines (NaN: none).
        dangerous_states: True Dangerous states scored (the miss rate's support, from the
            confusion matrix; NaN when unknown).
        alert_states: Same for Alert.
    """

    accuracy: float
    dangerous_error: float
    alert_error: float
    false_warning: float = math.nan
    false_warning_recorded: bool = True
    naming_ok: bool | None = None
    baseline_accuracy: float = math.nan
    baseline_dangerous_error: float = math.nan
    baseline_alert_error: float = math.nan
    dangerous_states: float = math.nan
    alert_states: float = math.nan

    def missing(self, names: tuple[str, ...] = _CANDIDATE_NUMBERS) -> list[str]:
        """Names of the numbers that are absent, not numbers, or not finite."""
        return [name for name in names if not finite(getattr(self, name))]

    def out_of_range(self) -> list[str]:
        """Names of the (finite) numbers outside ``[0, 1]``."""
        return [
            f"{name} {getattr(self, name):g}"
            for name in _CANDIDATE_NUMBERS
            if finite(getattr(self, name)) and not 0.0 <= getattr(self, name) <= 1.0
        ]

    def valid(self) -> bool:
        """Complete and in range as a champion.

        Accuracy, miss rates and the false-warning rate must be there, except a false-warning
        rate never recorded (:attr:`false_warning_recorded`: champions registered before that
        rule); everything present lies in ``[0, 1]``.
        """
        needed = _CANDIDATE_NUMBERS if self.false_warning_recorded else _NUMBERS
        return not self.missing(needed) and not self.out_of_range()


@dataclass(frozen=True)
class GateMetrics:
    """Gate inputs of one model: per-dataset metrics and the id of the audit set they come from."""

    datasets: dict[str, DatasetMetrics]
    audit_id: str | None = None
    recipe_id: str | None = None

    @classmethod
    def from_risk_metrics(
        cls,
        risk: Mapping[str, Any],
        audit_id: str | None = None,
        clustering: Mapping[str, Any] | None = None,
        recipe_id: str | None = None,
    ) -> GateMetrics:
        """Read the gate's numbers from the content of ``metrics/risk.json``.

        ``risk`` is ``{dataset: {"accuracy": a, "error": {level: miss rate}, ...}}``, read by
        :func:`prlp.metrics.parse_risk` in its lenient mode (a value that is not a JSON number
        reads as absent, and becomes NaN: the candidate is rejected); then :meth:`from_risk`.
        """
        return cls.from_risk(parse_risk(risk, lenient=True), audit_id, clustering, recipe_id)

    @classmethod
    def from_risk(
        cls,
        risk: Mapping[str, RiskMetrics],
        audit_id: str | None = None,
        clustering: Mapping[str, Any] | None = None,
        recipe_id: str | None = None,
    ) -> GateMetrics:
        """The gate's numbers from typed risk metrics (:func:`prlp.metrics.read_risk`).

        Args:
            risk: ``{dataset: RiskMetrics}`` (the runtime view; other views are ignored).
            audit_id: Identifier of the audit data the metrics were computed on.
            clustering: Content of ``metrics/clustering.json`` (for ``naming.ok``); None = no
                naming information (the gate then refuses the candidate).
            recipe_id: Identifier of the code and params that computed them
                (:func:`prlp.registry.tracking.recipe_id_from_lock`).

        Returns:
            The gate metrics; absent numbers become NaN (and reject the candidate).
        """
        out = {
            str(ds): DatasetMetrics(
                accuracy=_number(m.accuracy),
                dangerous_error=_number(m.dangerous_error),
                alert_error=_number(m.alert_error),
                false_warning=_number(m.false_warning),
                naming_ok=naming_ok(clustering, str(ds)),
                **_best_baselines(m),
                dangerous_states=_support(m, DANGEROUS),
                alert_states=_support(m, ALERT),
            )
            for ds, m in risk.items()
        }
        return cls(datasets=out, audit_id=audit_id, recipe_id=recipe_id)

    def to_json(self) -> str:
        """Compact JSON (used as a model-version tag); NaN is written as null."""
        body = {
            ds: {
                **{
                    k: (getattr(m, k) if finite(getattr(m, k)) else None)
                    for k in _RECORDED
                    if k != "false_warning" or m.false_warning_recorded
                },
                "naming_ok": m.naming_ok,
                **{k: getattr(m, k) for k in _SUPPORT if finite(getattr(m, k))},
            }
            for ds, m in sorted(self.datasets.items())
        }
        return json.dumps(
            {"audit_id": self.audit_id, "recipe_id": self.recipe_id, "datasets": body},
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> GateMetrics:
        """Inverse of :meth:`to_json`.

        A tag without ``naming_ok`` reads as None; one without ``false_warning`` (written before
        the gate read it) as not recorded, while a ``false_warning`` that is there but not a
        number reads as NaN (an invalid champion). A dataset entry that is not an object is
        kept with every number NaN (an invalid champion: dropping it would skip the champion
        comparison on that dataset).
        """
        raw = json.loads(text)
        datasets = {}
        entries = raw.get("datasets") if isinstance(raw, Mapping) else None
        for ds, m in (entries if isinstance(entries, Mapping) else {}).items():
            if not isinstance(m, Mapping):  # kept, all NaN: an invalid champion, not a gap
                m = {"false_warning": None}
            datasets[str(ds)] = DatasetMetrics(
                **{k: _number(m.get(k)) for k in _RECORDED},
                false_warning_recorded="false_warning" in m,
                naming_ok=m.get("naming_ok") if isinstance(m.get("naming_ok"), bool) else None,
                **{k: _number(m.get(k)) for k in _SUPPORT},
            )
        audit = raw.get("audit_id") if isinstance(raw, Mapping) else None
        recipe = raw.get("recipe_id") if isinstance(raw, Mapping) else None
        return cls(
            datasets=datasets,
            audit_id=audit if isinstance(audit, str) else None,
            recipe_id=recipe if isinstance(recipe, str) else None,
        )


def naming_ok(clustering: Mapping[str, Any] | None, dataset: str) -> bool | None:
    """Whether ``clustering.json`` confirms the four level names of ``dataset``.

    The entry is read by :func:`prlp.metrics.parse_clustering` (leniently). True only when its
    verdict ``naming.ok`` is true, ``naming.missing`` is empty, ``k`` is 4 and ``levels`` names
    all four levels, each on its own cluster: a verdict that contradicts its own entry does not
    pass. None when the file, the
    dataset's entry or its verdict is absent or unreadable (the gate refuses either way).
    """
    if not isinstance(clustering, Mapping) or dataset not in clustering:
        return None
    try:
        entry = parse_clustering({dataset: clustering[dataset]}, lenient=True)[dataset]
    except InputError:
        return None
    return entry.names_confirmed()


def _best_baselines(m: RiskMetrics) -> dict[str, float]:
    """Best accuracy and lowest miss rates over the baselines of one dataset entry.

    Every baseline of :data:`_BASELINES` must be there with all three numbers finite shares:
    otherwise all three are NaN and the baseline checks fail (leaving out the stronger
    baseline, or writing it as a string, must not lower the bar).
    """
    if not all(b in m.baselines for b in _BASELINES):
        return dict.fromkeys(_BASELINE_NUMBERS, math.nan)
    found = [m.baselines[b] for b in _BASELINES]
    numbers = [(b.accuracy, b.dangerous_error, b.alert_error) for b in found]
    if not all(finite(v) and 0.0 <= float(v) <= 1.0 for row in numbers for v in row):
        return dict.fromkeys(_BASELINE_NUMBERS, math.nan)
    return {
        "baseline_accuracy": max(float(row[0]) for row in numbers),
        "baseline_dangerous_error": min(float(row[1]) for row in numbers),
        "baseline_alert_error": min(float(row[2]) for row in numbers),
    }


def _support(m: RiskMetrics, level: str) -> float:
    """True states of ``level`` scored (the row sum of the confusion matrix; NaN: unknown).

    NaN when the labels or the confusion are absent, malformed or hold a non-finite or
    negative count.
    """
    if level not in m.labels or len(m.confusion) != len(m.labels):
        return math.nan
    row = m.confusion[m.labels.index(level)]
    if not row or not all(math.isfinite(v) and v >= 0 for v in row):
        return math.nan
    return float(sum(row))


def _number(value: Any) -> float:
    """A JSON number as float; anything else (string, boolean, list, None) is NaN."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    try:
        return float(value)
    except OverflowError:  # an integer beyond float range is not a share either
        return math.nan


def finite(value: Any) -> bool:
    """A JSON number (not a boolean) that is finite."""
    return isinstance(value, float | int) and not isinstance(value, bool) and math.isfinite(value)
