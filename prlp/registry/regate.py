"""Re-gate: the audited way past a champion whose recorded numbers were wrong.

When the champion's numbers cannot be trusted (for example it was promoted before the gate
range-checked them, so every later candidate is rejected), an operator re-gates a version with
a reason: ``prlp registry regate --version N --reason "..."``
(:func:`prlp.registry.promotion.gate_version` with ``regate_reason``). The comparison with the
champion is skipped; every other rule of :func:`prlp.registry.gate.decide` still applies. Who
asked (``$PRLP_USER``, else the login name, and the host), why and when are tags on the version
(``prlp.gate.mode=regate``, ``prlp.gate.regate.*``), on its run, on the registered model
(``prlp.gate.regate.last``) and on the champion it replaced (``prlp.gate.superseded_by``).

This module holds those rules and records; the locked gate section calls them.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from prlp.errors import InputError
from prlp.registry.gate import GateDecision
from prlp.registry.models import RISK
from prlp.registry.serving import SUPERSEDED_TAG

if TYPE_CHECKING:
    from mlflow import MlflowClient

__all__ = ["MIN_REASON_CHARS", "actor", "check_reason", "record_regate", "regate_tags"]

MIN_REASON_CHARS = 10
_TAG_CHARS = 5000  # MLflow's cap on a tag value

Retry = Callable[[Callable[[], Any], str], Any]
CLEARED_TAG = "prlp.gate.superseded_cleared"
"""Version tag: the re-gate that promoted a superseded version again (its note moves here)."""


def check_reason(reason: str | None) -> None:
    """Refuse a re-gate without a real reason (None means a normal gate: nothing to check).

    Raises:
        InputError: The reason is shorter than :data:`MIN_REASON_CHARS` characters.
    """
    if reason is not None and len(reason.strip()) < MIN_REASON_CHARS:
        raise InputError(
            f"a re-gate needs a reason of at least {MIN_REASON_CHARS} characters (--reason)"
        )


def actor() -> str:
    """Who runs this process, for audit tags: ``$PRLP_USER`` (else the login name) ``@host``."""
    import getpass

    user = os.environ.get("PRLP_USER")
    if not user:
        try:
            user = getpass.getuser()
        except (KeyError, OSError):
            user = f"uid{os.getuid()}"
    return f"{user}@{socket.gethostname()}"


def regate_tags(reason: str | None, champion_version: str | None) -> dict[str, str]:
    """The mode tag of a gate decision, plus who/why/which champion for a re-gate.

    Args:
        reason: The re-gate reason, None for a normal gate.
        champion_version: The champion at decision time (None: there was none).
    """
    if reason is None:
        return {"prlp.gate.mode": "gate"}
    return {
        "prlp.gate.mode": "regate",
        "prlp.gate.regate.reason": reason.strip()[:_TAG_CHARS],
        "prlp.gate.regate.by": actor(),
        "prlp.gate.regate.champion_before": champion_version or "none",
    }


def record_regate(
    client: MlflowClient,
    retry: Retry,
    decision: GateDecision,
    reason: str,
    *,
    version: str,
    champion_version: str | None,
    was_superseded: bool = False,
) -> None:
    """Tag the registered model, and the champion a promoted re-gate replaced.

    Args:
        client: MLflow client.
        retry: ``retry(call, what)`` with the registry's retry policy.
        decision: The applied decision.
        reason: The operator's reason.
        version: The re-gated ``prlp-risk`` version.
        champion_version: The champion before the decision (None: there was none).
        was_superseded: The version carried :data:`SUPERSEDED_TAG`; a promoted re-gate records
            itself under :data:`CLEARED_TAG` and removes it (serving refuses a superseded one).
    """
    note = f"v{version} {decision.verdict} by {actor()}: {reason.strip()}"[:_TAG_CHARS]
    retry(
        lambda: client.set_registered_model_tag(RISK, "prlp.gate.regate.last", note),
        "record the re-gate",
    )
    if decision.promote and was_superseded:
        retry(
            lambda: client.set_model_version_tag(
                RISK, version, "prlp.gate.superseded_cleared", note
            ),
            "record the re-gate that cleared the version",
        )
        retry(
            lambda: client.delete_model_version_tag(RISK, version, SUPERSEDED_TAG),
            "clear the version's superseded tag",
        )
    if decision.promote and champion_version is not None and champion_version != version:
        retry(
            lambda: client.set_model_version_tag(RISK, champion_version, SUPERSEDED_TAG, note),
            "record the re-gate on the old champion",
        )
