"""The gate rules a version is judged by: recorded at registration, only ever tightened after.

:func:`prlp.registry.register.register_and_gate` records the ``gate`` section and the required
datasets it registered a version under (tag ``prlp.gate.rules``). Every later gate of that
version (``prlp registry promote``, a re-check, an audited re-gate) must apply rules at least as
strict: otherwise whoever runs the command could pass a rejected model by handing it a laxer
params file. Tightening stays possible (a re-check of the champion under stricter thresholds).
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping

from prlp.config import GateParams
from prlp.errors import InputError

__all__ = ["RULES_TAG", "check_rules", "rules_tags"]

RULES_TAG = "prlp.gate.rules"

STRICTER_WHEN_LOWER = (
    "max_dangerous_error",
    "max_alert_error",
    "max_false_warning",
    "error_tolerance",
    "max_accuracy_drop",
)
"""Gate fields whose lower value rejects more."""
STRICTER_WHEN_HIGHER = ("min_level_states", "min_accuracy")
"""Gate fields whose higher value rejects more."""


def rules_tags(gate: GateParams, required: Collection[str]) -> dict[str, str]:
    """The version tag recording the rules it is registered under."""
    rules = {"gate": gate.model_dump(), "datasets": sorted(required)}
    return {RULES_TAG: json.dumps(rules, sort_keys=True)}


def check_rules(
    tags: Mapping[str, str], gate: GateParams, required: Collection[str], version: str
) -> None:
    """Refuse gate rules laxer than those the version was registered under.

    Args:
        tags: The ``prlp-risk`` version's tags.
        gate: The thresholds about to be applied.
        required: The datasets about to be required.
        version: The version (named in the error).

    Raises:
        InputError: No rules were recorded, or ``gate``/``required`` loosen one of them.
    """
    text = tags.get(RULES_TAG)
    try:
        recorded = json.loads(text) if text else None
        registered = GateParams(**recorded["gate"]) if recorded else None
        datasets = set(recorded["datasets"]) if recorded else set()
    except (ValueError, TypeError, KeyError) as exc:
        raise InputError(f"version {version}: unreadable {RULES_TAG} tag ({exc})") from exc
    if registered is None:
        raise InputError(
            f"version {version} carries no {RULES_TAG} tag (the gate rules prlp registry log "
            "registers a version under): there is nothing to hold the gate to"
        )
    loosened = [
        f"{name} {getattr(registered, name)} -> {getattr(gate, name)}"
        for name in STRICTER_WHEN_LOWER
        if getattr(gate, name) > getattr(registered, name)
    ] + [
        f"{name} {getattr(registered, name)} -> {getattr(gate, name)}"
        for name in STRICTER_WHEN_HIGHER
        if getattr(gate, name) < getattr(registered, name)
    ]
    dropped = sorted(datasets - set(required))
    if dropped:
        loosened.append(f"datasets no longer required: {', '.join(dropped)}")
    if loosened:
        raise InputError(
            f"version {version} was registered under stricter gate rules; the given params "
            f"loosen {'; '.join(loosened)}. A version's rules can only be tightened after it is "
            "registered: change params.yaml and retrain to register under new rules"
        )
