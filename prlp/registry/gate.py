"""Promotion gate: the pure decision whether a candidate risk model replaces the champion.

The rule (``gate`` section of ``params.yaml``), checked in this order; the first failing step
rejects the candidate with a one-sentence reason:

1. **Complete metrics.** For every dataset the candidate reports (top-level keys of
   ``metrics/risk.json``), a finite overall ``accuracy``, finite ``Dangerous`` and ``Alert`` miss
   rates (``error``) and a finite ``false_warning`` rate. Only JSON numbers count: a string
   (``"0.9"``), a boolean or a list is *not* a number and counts as missing. The gate reads the
   **runtime view** (the top-level keys of each dataset entry); other views (``"views": {"paper":
   ...}``) are ignored, and so is a top-level ``"views"`` key.
2. **Ranges.** Accuracy, miss rates and the false-warning rate are shares: each must lie in
   ``[0, 1]``.
3. **Coverage.** The candidate must report every dataset of ``params.datasets`` (the
   ``required`` argument) and every dataset the champion reports: a candidate cannot skip a
   comparison by leaving out a dataset or by reporting only datasets the champion lacks.
4. **Level names.** ``metrics/clustering.json[ds]["naming"]["ok"]`` must be ``true`` for every
   dataset, with no ``missing`` level and all four levels in ``levels`` (:func:`naming_ok`):
   risk levels whose names the semantic rule could not confirm are never promoted (absent or
   self-contradicting counts as not confirmed).
5. **Absolute thresholds.** Dangerous miss rate ``< max_dangerous_error``, Alert miss rate
   ``< max_alert_error``, false-warning rate (truly safe states called Dangerous or Alert)
   ``< max_false_warning`` (strictly below) and accuracy ``>= min_accuracy`` (the floor). The
   false-warning limit is what stops a classifier biased towards the risky levels (a warning
   operating point pushed to the extreme, :mod:`prlp.risk.operating_point`) from buying low miss
   rates with a warning that cries wolf: the baselines are classified by the same biased
   classifier, so the baseline checks alone would not see it. Each dataset must also have
   scored at least ``min_level_states`` true Dangerous and true Alert states (the miss rates'
   support, from the confusion matrix; unknown fails): a perfect score on two Dangerous states
   says nothing.
5b. **Against the baselines** (``baselines`` of each dataset entry: constant velocity and
   persistence, scored on the same frames): accuracy ``>=`` the better baseline's, and each miss
   rate ``<=`` the better baseline's ``+ error_tolerance``. The platform never serves a model that
   a baseline beats; a candidate without baseline numbers fails these checks.
6. **Against the champion** (when there is one): each miss rate and the false-warning rate
   ``<= champion + error_tolerance`` and accuracy ``>= champion - max_accuracy_drop`` on every
   dataset (a champion recorded before the false-warning rule has no such number; that one
   comparison is then left out and the reason says so, the absolute limit still applies; a
   recorded number that is not a valid share makes the champion invalid). The
   champion's numbers must themselves be complete and in range: a champion whose recorded
   numbers are invalid (registered before these checks) rejects every candidate until an
   operator re-gates against it (``prlp registry regate --reason``), which is recorded.

**Tie rule.** A candidate whose numbers are equal to the champion's, or worse by no more than the
tolerances, counts as *not worse* and is promoted: the newer model (trained on the newer data)
wins ties. The absolute thresholds bound how far repeated within-tolerance promotions can drift.
Comparisons at the tolerance boundary are inclusive (a 1e-12 slack absorbs float rounding); the
absolute thresholds are strict (the accuracy floor is inclusive).

**Audit set.** Champion numbers are comparable only when measured on the same audit set. When
the ids differ (one side without an id counts as different; both without one, e.g. metrics
registered outside a DVC workspace, count as the same), the champion's numbers are not used:
the caller must re-evaluate the champion on the candidate's audit set (see
:func:`prlp.registry.register.register_and_gate`), otherwise the candidate is rejected —
unless both carry the same *recipe id* (the code and params of the evaluation,
:func:`prlp.registry.tracking.recipe_id_from_lock`): the evaluation is a deterministic function
of recipe and audit set, so the champion's recipe evaluated on the candidate's audit set gives
the candidate's own numbers, a tie, and the decision rests on steps 1-5b (the nightly retrain:
same recipe, more data). A champion with no readable recorded numbers at all is invalid too.

**Re-gate** (``regate=True``): the comparison with the champion (step 6 and the audit-set rule)
is skipped; steps 1-5 still apply. It is the documented way out when the champion's numbers were
wrong; :mod:`prlp.registry.regate` records who asked and why.

Nothing here talks to MLflow; :mod:`prlp.registry.promotion` applies the decision.
"""

from __future__ import annotations

import json
from collections.abc import Collection
from dataclasses import asdict, dataclass, field
from typing import Any

from prlp.config import GateParams
from prlp.io import missing_as_null
from prlp.metrics import ALERT, DANGEROUS
from prlp.registry.gate_inputs import DatasetMetrics, GateMetrics, finite, naming_ok

__all__ = ["Check", "DatasetMetrics", "GateDecision", "GateMetrics", "decide", "naming_ok"]

_SLACK = 1e-12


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
        value, limit = f"{self.value:.4f}", f"{self.limit:.4f}"
        if value == limit:  # the rounding would hide why the check went this way
            value, limit = f"{self.value:.10g}", f"{self.limit:.10g}"
        return f"{self.dataset} {self.name} {value} vs {limit}: {verdict}"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data; a non-finite value or limit (a missing number) is None."""
        return missing_as_null(asdict(self))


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
            "checks": [c.to_dict() for c in self.checks],
        }

    def tags(self) -> dict[str, str]:
        """Tags written on the model version and the run (values capped at 5000 chars)."""
        return {
            "prlp.gate.decision": self.verdict,
            "prlp.gate.reason": self.reason[:5000],
            "prlp.gate.champion_before": self.champion_version or "none",
            "prlp.gate.numbers": _tag_json(self.numbers()),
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
    required: Collection[str] = (),
    version: str | None = None,
    champion_version: str | None = None,
    regate: bool = False,
) -> GateDecision:
    """Apply the promotion rule (see the module docstring).

    Args:
        candidate: The candidate's metrics.
        champion: The current champion's metrics, or None when there is no champion.
        params: Thresholds and tolerances.
        required: Datasets the candidate must report (``params.datasets``).
        version: The candidate's model version (recorded in the decision).
        champion_version: The champion's model version (recorded in the decision).
        regate: Skip the comparison with the champion (an audited re-gate; see module doc).

    Returns:
        The decision with every check that was made and a one-sentence reason.
    """

    def result(promote: bool, reason: str, checks: list[Check]) -> GateDecision:
        return GateDecision(promote, reason, candidate, champion, checks, version, champion_version)

    tie = ""

    if not candidate.datasets:
        return result(False, "incomplete metrics: the candidate reports no dataset", [])
    cand = sorted(candidate.datasets.items())
    missing = [f"{ds}: {', '.join(m.missing())}" for ds, m in cand if m.missing()]
    if missing:
        return result(False, f"incomplete metrics ({'; '.join(missing)})", [])
    bad = [f"{ds}: {', '.join(m.out_of_range())}" for ds, m in cand if m.out_of_range()]
    if bad:
        return result(False, f"metrics out of range [0, 1] ({'; '.join(bad)})", [])
    compare = champion is not None and not regate
    needed = set(required) | (set(champion.datasets) if compare and champion else set())
    absent = sorted(needed - set(candidate.datasets))
    if absent:
        why = "required by params.datasets or reported by the champion"
        return result(
            False, f"missing dataset(s) {', '.join(absent)} ({why}): every one must be gated", []
        )
    unnamed = [ds for ds, m in cand if m.naming_ok is not True]
    if unnamed:
        return result(
            False,
            f"risk-level names not confirmed on {', '.join(unnamed)} "
            "(metrics/clustering.json naming.ok is not true)",
            [],
        )
    if compare and champion is not None:
        if not champion.datasets:
            return result(
                False,
                f"champion {champion_version} has no readable recorded numbers "
                "(its prlp.gate.metrics tag is missing or unreadable): re-gate against it "
                "(prlp registry regate --reason)",
                [],
            )
        invalid = sorted(ds for ds, m in champion.datasets.items() if not m.valid())
        if invalid:
            return result(
                False,
                f"champion {champion_version} has invalid recorded numbers on "
                f"{', '.join(invalid)}: fix them or re-gate (prlp registry regate --reason)",
                [],
            )
        if candidate.audit_id != champion.audit_id:  # one unknown counts as different
            if candidate.recipe_id is None or candidate.recipe_id != champion.recipe_id:
                return result(
                    False,
                    f"champion {champion_version} was evaluated on audit set "
                    f"{champion.audit_id or 'unknown'}, the candidate on "
                    f"{candidate.audit_id or 'unknown'}, with another or an unknown recipe: "
                    "re-evaluate the champion on the same audit set",
                    [],
                )
            tie = (
                f"champion {champion_version} was evaluated on audit set {champion.audit_id} "
                f"with the same recipe (code and params {candidate.recipe_id}): on the "
                f"candidate's audit set {candidate.audit_id} its numbers are the candidate's, "
                "a tie"
            )
            compare = False
    checks: list[Check] = []
    for ds, m in cand:
        checks += _absolute_checks(ds, m, params) + _baseline_checks(ds, m, params)
        ref = champion.datasets.get(ds) if compare and champion is not None else None
        if ref is not None:
            checks += _champion_checks(ds, m, ref, params)
    failed = [c for c in checks if not c.passed]
    if failed:
        return result(False, "failed: " + "; ".join(c.describe() for c in failed), checks)
    if regate:
        return result(
            True,
            f"re-gate: every threshold is met (the comparison with champion "
            f"{champion_version or 'none'} was skipped on request)",
            checks,
        )
    if champion is None:
        return result(True, "no champion yet and every threshold is met", checks)
    if tie:
        return result(True, f"every threshold is met; {tie} (ties go to the candidate)", checks)
    unrecorded = sorted(ds for ds, m in champion.datasets.items() if not m.false_warning_recorded)
    left_out = (
        f"; the false-warning comparison was left out on {', '.join(unrecorded)} (champion "
        f"{champion_version} recorded no false-warning rate: registered before that rule)"
        if unrecorded
        else ""
    )
    return result(
        True,
        f"every threshold is met and not worse than champion {champion_version} beyond the "
        f"tolerances on {', '.join(sorted(champion.datasets))} (ties go to the candidate)"
        + left_out,
        checks,
    )


_TAG_LIMIT = 5000
"""Longest tag value written (MLflow's limit for a model-version tag)."""


def _tag_json(numbers: dict[str, Any]) -> str:
    """``numbers`` as JSON that fits a tag (never cut mid-JSON).

    Without the checks (they are in the gate report) when too long, and a pointer to the report
    when even that is too long.
    """
    text = json.dumps(numbers, sort_keys=True)
    if len(text) <= _TAG_LIMIT:
        return text
    short = {k: v for k, v in numbers.items() if k != "checks"}
    short["checks"] = "omitted (too long for a tag): see the gate report artifact"
    text = json.dumps(short, sort_keys=True)
    if len(text) <= _TAG_LIMIT:
        return text
    return json.dumps({"omitted": "too long for a tag: see the gate report artifact"})


def _absolute_checks(ds: str, m: DatasetMetrics, params: GateParams) -> list[Check]:
    return [
        Check(
            ds,
            f"{DANGEROUS} miss rate < threshold",
            m.dangerous_error,
            params.max_dangerous_error,
            m.dangerous_error < params.max_dangerous_error,
        ),
        Check(
            ds,
            f"{ALERT} miss rate < threshold",
            m.alert_error,
            params.max_alert_error,
            m.alert_error < params.max_alert_error,
        ),
        Check(
            ds,
            "false-warning rate < threshold",
            m.false_warning,
            params.max_false_warning,
            m.false_warning < params.max_false_warning,
        ),
        Check(
            ds,
            "accuracy >= floor",
            m.accuracy,
            params.min_accuracy,
            m.accuracy >= params.min_accuracy - _SLACK,
        ),
        *(
            Check(
                ds,
                f"true {name} states scored >= minimum",
                states,
                params.min_level_states,
                finite(states) and states >= params.min_level_states,
            )
            for name, states in ((DANGEROUS, m.dangerous_states), (ALERT, m.alert_states))
        ),
    ]


def _baseline_checks(ds: str, m: DatasetMetrics, params: GateParams) -> list[Check]:
    """The candidate against the better baseline on the same frames (NaN baseline: fails)."""
    checks = [
        Check(
            ds,
            f"{name} miss rate <= best baseline + tolerance",
            value,
            best + params.error_tolerance,
            finite(best) and value <= best + params.error_tolerance + _SLACK,
        )
        for name, value, best in (
            (DANGEROUS, m.dangerous_error, m.baseline_dangerous_error),
            (ALERT, m.alert_error, m.baseline_alert_error),
        )
    ]
    best = m.baseline_accuracy
    checks.append(
        Check(
            ds,
            "accuracy >= best baseline",
            m.accuracy,
            best,
            finite(best) and m.accuracy >= best - _SLACK,
        )
    )
    return checks


def _champion_checks(
    ds: str, m: DatasetMetrics, ref: DatasetMetrics, params: GateParams
) -> list[Check]:
    checks = [
        Check(
            ds, f"{name} miss rate <= champion + tolerance", value, limit, value <= limit + _SLACK
        )
        for name, value, limit in (
            (DANGEROUS, m.dangerous_error, ref.dangerous_error + params.error_tolerance),
            (ALERT, m.alert_error, ref.alert_error + params.error_tolerance),
        )
    ]
    if ref.false_warning_recorded:  # a valid champion's recorded rate is a finite share
        limit = ref.false_warning + params.error_tolerance
        checks.append(
            Check(
                ds,
                "false-warning rate <= champion + tolerance",
                m.false_warning,
                limit,
                m.false_warning <= limit + _SLACK,
            )
        )
    floor = ref.accuracy - params.max_accuracy_drop
    checks.append(
        Check(
            ds, "accuracy >= champion - max drop", m.accuracy, floor, m.accuracy >= floor - _SLACK
        )
    )
    return checks
