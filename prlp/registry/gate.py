"""Promotion gate: the pure decision whether a candidate risk model replaces the champion.

The rule (``gate`` section of ``params.yaml``), applied to every dataset the candidate was
evaluated on (one top-level key of ``metrics/risk.json`` each):

1. **Complete metrics.** The candidate must report a finite overall accuracy and finite
   Dangerous and Alert miss rates for every dataset. Anything missing or NaN rejects it: the gate
   never promotes on incomplete metrics.
2. **Absolute thresholds.** Dangerous miss rate ``< max_dangerous_error`` and Alert miss rate
   ``< max_alert_error`` (strictly below).
3. **Against the champion** (when there is one and it has metrics for that dataset on the same
   audit set): each miss rate ``<= champion + error_tolerance`` and accuracy
   ``>= champion - max_accuracy_drop``.

**Tie rule.** A candidate whose numbers are equal to the champion's, or worse by no more than the
tolerances, counts as *not worse* and is promoted: the newer model (trained on the newer data)
wins ties. The absolute thresholds bound how far repeated within-tolerance promotions can drift.
Comparisons at the tolerance boundary are inclusive (a 1e-12 slack absorbs float rounding); the
absolute thresholds are strict.

**Audit set.** Champion numbers are comparable only when measured on the same audit set. When
both sides carry an audit id and the ids differ, the champion's numbers are not used: the caller
must re-evaluate the champion on the candidate's audit set (see
:func:`prlp.registry.promotion.register_and_gate`), otherwise the candidate is rejected.

Nothing here talks to MLflow; :mod:`prlp.registry.promotion` applies the decision.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from prlp.config import GateParams

DANGEROUS = "Dangerous"
ALERT = "Alert"
_SLACK = 1e-12


@dataclass(frozen=True)
class DatasetMetrics:
    """The numbers the gate reads for one dataset (NaN where the source lacked them)."""

    accuracy: float
    dangerous_error: float
    alert_error: float

    def missing(self) -> list[str]:
        """Names of the numbers that are absent or not finite."""
        return [name for name, value in asdict(self).items() if not _finite(value)]


@dataclass(frozen=True)
class GateMetrics:
    """Gate inputs of one model: per-dataset metrics and the id of the audit set they come from."""

    datasets: dict[str, DatasetMetrics]
    audit_id: str | None = None

    @classmethod
    def from_risk_metrics(cls, risk: Mapping[str, Any], audit_id: str | None = None) -> GateMetrics:
        """Read the gate's numbers from the content of ``metrics/risk.json``.

        Args:
            risk: ``{dataset: {"accuracy": a, "error": {level: miss rate}, ...}}``.
            audit_id: Identifier of the audit data the metrics were computed on.

        Returns:
            The gate metrics; absent values become NaN (and later reject the candidate).
        """
        out: dict[str, DatasetMetrics] = {}
        for ds, block in risk.items():
            block = block if isinstance(block, Mapping) else {}
            error = block.get("error") if isinstance(block.get("error"), Mapping) else {}
            out[str(ds)] = DatasetMetrics(
                accuracy=_number(block.get("accuracy")),
                dangerous_error=_number(error.get(DANGEROUS)),
                alert_error=_number(error.get(ALERT)),
            )
        return cls(datasets=out, audit_id=audit_id)

    def to_json(self) -> str:
        """Compact JSON (used as a model-version tag); NaN is written as null."""
        body = {
            ds: {k: (v if _finite(v) else None) for k, v in asdict(m).items()}
            for ds, m in sorted(self.datasets.items())
        }
        return json.dumps({"audit_id": self.audit_id, "datasets": body}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> GateMetrics:
        """Inverse of :meth:`to_json`."""
        raw = json.loads(text)
        datasets = {
            ds: DatasetMetrics(**{k: _number(v) for k, v in m.items()})
            for ds, m in raw.get("datasets", {}).items()
        }
        return cls(datasets=datasets, audit_id=raw.get("audit_id"))


@dataclass(frozen=True)
class Check:
    """One comparison of the gate: ``value <op> limit`` for a dataset."""

    dataset: str
    name: str
    value: float
    limit: float
    passed: bool

    def describe(self) -> str:
        """Human-readable line, e.g. ``kitti Dangerous miss rate 0.031 < 0.050: ok``."""
        verdict = "ok" if self.passed else "FAILED"
        return f"{self.dataset} {self.name} {self.value:.4f} vs {self.limit:.4f}: {verdict}"


@dataclass(frozen=True)
class GateDecision:
    """The outcome of the gate for one candidate version."""

    promote: bool
    reason: str
    candidate: GateMetrics
    champion: GateMetrics | None
    checks: list[Check] = field(default_factory=list)
    version: str | None = None
    champion_version: str | None = None

    @property
    def verdict(self) -> str:
        """``"promoted"`` or ``"rejected"``."""
        return "promoted" if self.promote else "rejected"

    def numbers(self) -> dict[str, Any]:
        """Everything the decision was based on, as plain JSON-able data."""
        return {
            "candidate": json.loads(self.candidate.to_json()),
            "champion": json.loads(self.champion.to_json()) if self.champion else None,
            "checks": [asdict(c) for c in self.checks],
        }

    def tags(self) -> dict[str, str]:
        """Tags written on the model version and the run (values capped at 5000 chars)."""
        return {
            "prlp.gate.decision": self.verdict,
            "prlp.gate.reason": self.reason[:5000],
            "prlp.gate.champion_before": self.champion_version or "none",
            "prlp.gate.numbers": json.dumps(self.numbers(), sort_keys=True)[:5000],
        }

    def to_markdown(self) -> str:
        """A short report of the decision (logged as an artifact on the run)."""
        lines = [
            f"# Promotion gate: version {self.version or '?'} {self.verdict}",
            "",
            f"**Reason:** {self.reason}",
            "",
            f"Champion before: {self.champion_version or 'none'}",
            "",
        ]
        if self.checks:
            lines += ["| dataset | check | value | limit | result |", "|---|---|---|---|---|"]
            lines += [
                f"| {c.dataset} | {c.name} | {c.value:.4f} | {c.limit:.4f} | "
                f"{'ok' if c.passed else 'FAILED'} |"
                for c in self.checks
            ]
        return "\n".join(lines) + "\n"


def decide(
    candidate: GateMetrics,
    champion: GateMetrics | None,
    params: GateParams,
    *,
    version: str | None = None,
    champion_version: str | None = None,
) -> GateDecision:
    """Apply the promotion rule (see the module docstring).

    Args:
        candidate: The candidate's metrics.
        champion: The current champion's metrics, or None when there is no champion.
        params: Thresholds and tolerances.
        version: The candidate's model version (recorded in the decision).
        champion_version: The champion's model version (recorded in the decision).

    Returns:
        The decision with every check that was made and a one-sentence reason.
    """

    def result(promote: bool, reason: str, checks: list[Check]) -> GateDecision:
        return GateDecision(promote, reason, candidate, champion, checks, version, champion_version)

    if not candidate.datasets:
        return result(False, "incomplete metrics: the candidate reports no dataset", [])
    missing = [
        f"{ds}: {', '.join(m.missing())}"
        for ds, m in sorted(candidate.datasets.items())
        if m.missing()
    ]
    if missing:
        return result(False, f"incomplete metrics ({'; '.join(missing)})", [])
    if (
        champion is not None
        and candidate.audit_id
        and champion.audit_id
        and candidate.audit_id != champion.audit_id
    ):
        return result(
            False,
            f"champion {champion_version} was evaluated on audit set {champion.audit_id}, the "
            f"candidate on {candidate.audit_id}: re-evaluate the champion on the same audit set",
            [],
        )
    checks: list[Check] = []
    for ds, m in sorted(candidate.datasets.items()):
        checks.append(
            Check(
                ds,
                f"{DANGEROUS} miss rate < threshold",
                m.dangerous_error,
                params.max_dangerous_error,
                m.dangerous_error < params.max_dangerous_error,
            )
        )
        checks.append(
            Check(
                ds,
                f"{ALERT} miss rate < threshold",
                m.alert_error,
                params.max_alert_error,
                m.alert_error < params.max_alert_error,
            )
        )
        ref = champion.datasets.get(ds) if champion is not None else None
        if ref is None or ref.missing():
            continue
        for name, value, limit in (
            (DANGEROUS, m.dangerous_error, ref.dangerous_error + params.error_tolerance),
            (ALERT, m.alert_error, ref.alert_error + params.error_tolerance),
        ):
            checks.append(
                Check(
                    ds,
                    f"{name} miss rate <= champion + tolerance",
                    value,
                    limit,
                    value <= limit + _SLACK,
                )
            )
        floor = ref.accuracy - params.max_accuracy_drop
        checks.append(
            Check(
                ds,
                "accuracy >= champion - max drop",
                m.accuracy,
                floor,
                m.accuracy >= floor - _SLACK,
            )
        )
    failed = [c for c in checks if not c.passed]
    if failed:
        return result(False, "failed: " + "; ".join(c.describe() for c in failed), checks)
    if champion is None:
        return result(True, "no champion yet and every threshold is met", checks)
    compared = sorted(set(candidate.datasets) & set(champion.datasets))
    if not compared:
        return result(
            True, "every threshold is met; the champion has no metrics on these datasets", checks
        )
    return result(
        True,
        f"every threshold is met and not worse than champion {champion_version} beyond the "
        f"tolerances on {', '.join(compared)} (ties go to the candidate)",
        checks,
    )


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _finite(value: float) -> bool:
    return isinstance(value, float | int) and math.isfinite(value)
