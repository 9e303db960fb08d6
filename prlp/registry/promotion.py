"""Apply the promotion gate in the registry: aliases ``challenger`` and ``champion``.

A newly registered ``prlp-risk`` version (with its trajectory and classifier versions) becomes
``challenger``. The gate (:func:`prlp.registry.gate.decide`) compares it with the current
``champion``; if it passes, ``champion`` moves to it (components first, ``prlp-risk`` last: the
``prlp-risk`` alias is the one serving reads) and ``challenger`` is removed from it. A rejected
version stays registered and keeps ``challenger`` until a newer candidate arrives; it is never
aliased ``champion``. Decision, reason and numbers are tags on the version and on the run, plus a
markdown artifact ``gate/decision-v<version>.md`` on the run.

**Re-gate** (``regate_reason``; :mod:`prlp.registry.regate`): the comparison with the champion
is skipped, every other rule still applies, and who asked and why are recorded.

**Concurrency.** An MLflow alias points at exactly one version, so there is always at most one
champion; the danger of two retrains finishing together is a lost update. The read-decide-write
section therefore runs under :class:`prlp.registry.lock.RegistryLock`, a mutex in the registry
itself. As fences, the gate renews its lease before each group of writes and stops if it was
taken over (:meth:`~prlp.registry.lock.RegistryLock.renew`), every decision increments
``prlp.gate.sequence`` on ``prlp-risk``, and the champion alias is read back after it is set: a
mismatch raises.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Mapping
from typing import TYPE_CHECKING, Any

from prlp.config import GateParams, MlflowParams
from prlp.errors import InputError, PRLPError
from prlp.registry.client import with_retries
from prlp.registry.gate import GateDecision, GateMetrics, decide
from prlp.registry.lock import RegistryLock
from prlp.registry.models import (
    CLASSIFIER,
    MODEL_NAMES,
    RISK,
    TRAJECTORY,
)
from prlp.registry.regate import SUPERSEDED_TAG, check_reason, record_regate, regate_tags
from prlp.registry.rules import check_rules
from prlp.registry.serving import CHAMPION_ALIAS, CHAMPION_TAG

if TYPE_CHECKING:
    from mlflow import MlflowClient
    from mlflow.entities.model_registry import ModelVersion

CHAMPION = CHAMPION_ALIAS
CHALLENGER = "challenger"
METRICS_TAG = "prlp.gate.metrics"
SEQUENCE_TAG = "prlp.gate.sequence"


def require_version(client: MlflowClient, name: str, version: str) -> None:
    """Refuse a version number the registry does not hold.

    Raises:
        InputError: ``name`` has no version ``version``.
    """
    from mlflow.exceptions import MlflowException

    try:
        client.get_model_version(name, version)
    except MlflowException as exc:
        if getattr(exc, "error_code", "") == "RESOURCE_DOES_NOT_EXIST":
            raise InputError(f"--version {version}: {name} has no such version") from exc
        raise


def version_by_alias(client: MlflowClient, name: str, alias: str) -> ModelVersion | None:
    """The version of ``name`` behind ``alias``, or None (no such alias or model)."""
    from mlflow.exceptions import MlflowException

    try:
        return client.get_model_version_by_alias(name, alias)
    except MlflowException as exc:
        if exc.error_code in ("RESOURCE_DOES_NOT_EXIST", "INVALID_PARAMETER_VALUE", "NOT_FOUND"):
            return None
        raise


def stored_metrics(version: ModelVersion) -> GateMetrics | None:
    """The gate metrics recorded on a version at registration (None if absent or unreadable)."""
    text = (version.tags or {}).get(METRICS_TAG)
    if not text:
        return None
    try:
        return GateMetrics.from_json(text)
    except (ValueError, TypeError):
        return None


def gate_version(
    client: MlflowClient,
    version: str,
    gate: GateParams,
    mlflow_params: MlflowParams,
    *,
    required: Collection[str] = (),
    champion_metrics: Mapping[str, GateMetrics] | None = None,
    regate_reason: str | None = None,
    critical_hook: Callable[[], None] | None = None,
) -> GateDecision:
    """Run the gate on ``prlp-risk`` version ``version`` and move the aliases accordingly.

    Args:
        client: MLflow client.
        version: The candidate version of ``prlp-risk``.
        gate: Thresholds and tolerances.
        mlflow_params: Retry and lock settings.
        required: Datasets the candidate must report (``params.datasets``).
        champion_metrics: Champion metrics re-evaluated on the candidate's audit set, keyed by
            the champion version they belong to (used only if that version is still champion).
        regate_reason: Re-gate (skip the comparison with the champion), recording this reason
            and who asked (see the module docstring).
        critical_hook: Called inside the locked section (tests widen the race window with it).

    Returns:
        The decision (already applied).

    Raises:
        PRLPError: The version does not exist, is not fully registered, the re-gate reason is
            too short, or the fence check failed; RegistryUnavailableError when the server is
            gone.
    """
    check_reason(regate_reason)

    def retry(call: Callable[[], Any], what: str) -> Any:
        return with_retries(call, what, mlflow_params, client.tracking_uri)

    candidate = retry(lambda: client.get_model_version(RISK, str(version)), "read the candidate")
    if (candidate.tags or {}).get("prlp.status") != "registered":
        raise PRLPError(
            f"{RISK} version {version} is not fully registered "
            f"(prlp.status={candidate.tags.get('prlp.status')!r}); refusing to gate it"
        )
    check_rules(candidate.tags or {}, gate, required, str(candidate.version))
    _require_active_run(client, candidate, retry)
    with RegistryLock(client, mlflow_params) as lock:
        if critical_hook is not None:
            critical_hook()
        champ = version_by_alias(client, RISK, CHAMPION)
        cand_metrics = stored_metrics(candidate)
        early = _recheck_or_rollback(candidate, cand_metrics, champ, gate, required, regate_reason)
        if early is not None and "prlp.gate.decision" in (candidate.tags or {}):
            lock.renew()
            for key, value in early.tags().items():  # the original decision tags stay
                retry(
                    lambda k=key, v=value: client.set_model_version_tag(
                        RISK, candidate.version, k.replace("prlp.gate.", "prlp.gate.recheck.", 1), v
                    ),
                    "tag the version",
                )
            return early
        components = _components(candidate)
        lock.renew()  # every group of writes is fenced: a gate taken over stops here
        _clear_absent(client, components, CHALLENGER, retry)
        for name, ver in components.items():
            retry(
                lambda n=name, v=ver: client.set_registered_model_alias(n, CHALLENGER, v),
                "set challenger",
            )
        champ_metrics = None
        if champ is not None:
            override = (champion_metrics or {}).get(champ.version)
            champ_metrics = override if override is not None else stored_metrics(champ)
            if champ_metrics is None:
                champ_metrics = GateMetrics(datasets={})  # invalid: decide() refuses
        if early is not None:  # gated for the first time (e.g. a race lost to a newer one)
            decision = early
        elif cand_metrics is None:
            decision = GateDecision(
                False,
                f"version {version} has no readable {METRICS_TAG} tag (the numbers prlp "
                "registry log records): nothing to gate",
                GateMetrics(datasets={}),
                champ_metrics,
                [],
                str(candidate.version),
                str(champ.version) if champ else None,
            )
        else:
            decision = decide(
                cand_metrics,
                champ_metrics,
                gate,
                required=required,
                version=str(candidate.version),
                champion_version=str(champ.version) if champ else None,
                regate=regate_reason is not None,
            )
        registered = retry(lambda: client.get_registered_model(RISK), "read the registry")
        sequence = int((registered.tags or {}).get(SEQUENCE_TAG, "0")) + 1
        champ_version = str(champ.version) if champ is not None else None
        tags = {
            **decision.tags(),
            SEQUENCE_TAG: str(sequence),
            "prlp.gate.time": _now(),
            **regate_tags(regate_reason, champ_version),
        }
        lock.renew()
        for key, value in tags.items():
            retry(
                lambda k=key, v=value: client.set_model_version_tag(RISK, candidate.version, k, v),
                "tag the version",
            )
        if decision.promote:
            lock.renew()
            _clear_absent(client, components, CHAMPION, retry)
            for name, ver in components.items():  # RISK last: serving reads prlp-risk@champion
                retry(
                    lambda n=name, v=ver: client.set_registered_model_alias(n, CHAMPION, v),
                    "set champion",
                )
                retry(
                    lambda n=name: client.delete_registered_model_alias(n, CHALLENGER),
                    "clear challenger",
                )
            now = version_by_alias(client, RISK, CHAMPION)
            if now is None or now.version != candidate.version:
                raise PRLPError(
                    f"concurrent promotion detected: {RISK}@champion is "
                    f"{now.version if now else 'unset'} right after setting it to {version}"
                )
            retry(  # what serving holds the alias to: a champion moved by hand is not served
                lambda: client.set_registered_model_tag(RISK, CHAMPION_TAG, str(candidate.version)),
                "record the champion",
            )
        retry(
            lambda: client.set_registered_model_tag(RISK, SEQUENCE_TAG, str(sequence)),
            "record the gate sequence",
        )
        retry(
            lambda: client.set_registered_model_tag(
                RISK, "prlp.gate.last", f"v{candidate.version} {decision.verdict} (#{sequence})"
            ),
            "tag registry",
        )
        if regate_reason is not None:
            record_regate(
                client,
                retry,
                decision,
                regate_reason,
                version=str(version),
                champion_version=champ_version,
                was_superseded=SUPERSEDED_TAG in (candidate.tags or {}),
            )
    _record_on_run(client, candidate, decision, tags, mlflow_params)
    return decision


def _components(candidate: ModelVersion) -> dict[str, str]:
    """``{name: version}`` of the candidate's bundle, ``prlp-risk`` last."""
    tags = candidate.tags or {}
    out = {
        name: tags[f"prlp.version.{name}"]
        for name in (TRAJECTORY, CLASSIFIER)
        if f"prlp.version.{name}" in tags
    }
    out[RISK] = candidate.version
    assert list(out)[-1] == RISK and set(out) <= set(MODEL_NAMES)
    return out


def _clear_absent(
    client: MlflowClient,
    components: Mapping[str, str],
    alias: str,
    retry: Callable[[Callable[[], Any], str], Any],
) -> None:
    """Remove ``alias`` from the models the bundle lacks.

    A bundle serving constant velocity has no ``prlp-trajectory``: an alias left there would
    name an older bundle's LSTM as this one's.
    """
    for name in (n for n in MODEL_NAMES if n not in components):
        if version_by_alias(client, name, alias) is not None:
            retry(
                lambda n=name: client.delete_registered_model_alias(n, alias),
                f"clear a stale {alias}",
            )


def _require_active_run(
    client: MlflowClient, candidate: ModelVersion, retry: Callable[[Callable[[], Any], str], Any]
) -> None:
    """Refuse before anything moves when the candidate's run cannot record the decision."""
    if not candidate.run_id:
        return
    run = retry(lambda: client.get_run(candidate.run_id), "read the candidate's run")
    if run.info.lifecycle_stage != "active":
        raise PRLPError(
            f"{RISK} version {candidate.version}: its run {candidate.run_id} is "
            f"{run.info.lifecycle_stage}; restore it (mlflow runs restore --run-id ...) "
            "before gating, so the decision can be recorded on it"
        )


def _recheck_or_rollback(
    candidate: ModelVersion,
    stored: GateMetrics | None,
    champ: ModelVersion | None,
    gate: GateParams,
    required: Collection[str],
    regate_reason: str | None,
) -> GateDecision | None:
    """The decision when the candidate is the champion itself or older than it (else None).

    A version an audited re-gate replaced is rejected unless this is a re-gate too. The
    champion itself is re-checked against every rule but the comparison with itself; the
    aliases stay. An older version does not take the champion back: a rollback is an audited
    re-gate (``prlp registry regate``); one gated for the first time after a newer version won
    (two retrains racing) is rejected the same way. A version that already carries a decision
    keeps its tags (the caller writes the re-check under ``prlp.gate.recheck.*``).
    """
    numbers = stored or GateMetrics(datasets={})
    superseded = (candidate.tags or {}).get(SUPERSEDED_TAG)
    if superseded and regate_reason is None:
        return GateDecision(
            False,
            f"version {candidate.version} was replaced by an audited re-gate ({superseded}): "
            "only another re-gate (prlp registry regate) can promote it again",
            numbers,
            None,
            [],
            str(candidate.version),
            str(champ.version) if champ is not None else None,
        )
    if champ is None:
        return None
    version, champion = str(candidate.version), str(champ.version)
    if version == champion:
        recheck = decide(numbers, None, gate, required=required, version=version)
        verdict = "still meets every rule" if recheck.promote else "no longer meets the rules"
        return GateDecision(
            recheck.promote,
            f"version {version} is already champion and {verdict}"
            + ("" if recheck.promote else f" ({recheck.reason})"),
            numbers,
            None,
            recheck.checks,
            version,
            champion,
        )
    if regate_reason is None and int(version) < int(champion):
        return GateDecision(
            False,
            f"version {version} is older than champion {champion}: a rollback is an audited "
            "re-gate (prlp registry regate --version N --reason ...)",
            numbers,
            None,
            [],
            version,
            champion,
        )
    return None


def _record_on_run(
    client: MlflowClient,
    candidate: ModelVersion,
    decision: GateDecision,
    tags: Mapping[str, str],
    mp: MlflowParams,
) -> None:
    """Decision tags and the markdown summary on the candidate's run."""
    if not candidate.run_id:
        return
    run_id = candidate.run_id
    for key, value in {**tags, "prlp.gate.version": candidate.version}.items():
        with_retries(
            lambda k=key, v=value: client.set_tag(run_id, k, v),
            "tag the run",
            mp,
            client.tracking_uri,
        )
    with_retries(
        lambda: client.log_text(
            run_id, decision.to_markdown(), f"gate/decision-v{candidate.version}.md"
        ),
        "log the gate summary",
        mp,
        client.tracking_uri,
    )


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
