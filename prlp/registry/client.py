"""MLflow client factory and the retry policy used for every call to the tracking server.

Where the tracking store is, first match wins:

1. ``$MLFLOW_TRACKING_URI``;
2. ``params.mlflow.tracking_uri``;
3. ``sqlite:///<work dir>/mlflow.db`` with artifacts in ``<work dir>/mlartifacts``
   (:func:`prlp.paths.work_dir`, ``.prlp/`` by default). The plain file store is never used.

MLflow's own HTTP layer retries too (``MLFLOW_HTTP_REQUEST_MAX_RETRIES``, default 7 with backoff
factor 2: several minutes against a dead server). :func:`configure_environment` lowers it to one
retry with a short timeout, unless the user set those variables, so that the visible policy is
ours: ``params.mlflow.retries`` attempts after the first, waiting ``backoff_s``, then twice that,
and so on, then one :class:`RegistryUnavailableError` naming the server.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

from prlp.config import MlflowParams
from prlp.errors import PRLPError
from prlp.paths import work_dir

if TYPE_CHECKING:
    from mlflow import MlflowClient

T = TypeVar("T")

_ENV_DEFAULTS = {
    "MLFLOW_DISABLE_TELEMETRY": "true",
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "1",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "30",
    "MLFLOW_ENABLE_ASYNC_LOGGING": "false",
}


class RegistryUnavailableError(PRLPError):
    """The tracking server could not be reached after every retry."""


def configure_environment() -> None:
    """Set MLflow environment defaults (telemetry off, short HTTP retries); user values win."""
    for key, value in _ENV_DEFAULTS.items():
        os.environ.setdefault(key, value)


def tracking_uri(params: MlflowParams | None = None) -> str:
    """The tracking URI to use (see the module docstring for the order)."""
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    if params is not None and params.tracking_uri:
        return params.tracking_uri
    return f"sqlite:///{work_dir() / 'mlflow.db'}"


def artifact_root() -> str:
    """Where runs store artifacts when the tracking URI is a local database."""
    return (work_dir() / "mlartifacts").as_uri()


def make_client(params: MlflowParams | None = None) -> MlflowClient:
    """An ``MlflowClient`` for the configured tracking store (registry on the same store).

    Args:
        params: The ``mlflow`` section of params.yaml (None = defaults).

    Returns:
        The client. Nothing is contacted yet; see :func:`check_reachable`.
    """
    configure_environment()
    uri = tracking_uri(params)
    if uri.startswith("sqlite:///"):
        work_dir().mkdir(parents=True, exist_ok=True)
    from mlflow import MlflowClient

    return MlflowClient(tracking_uri=uri, registry_uri=uri)


def ensure_experiment(client: MlflowClient, name: str, params: MlflowParams | None = None) -> str:
    """Id of the experiment ``name``, created (artifacts under the work dir) if absent."""
    params = params or MlflowParams()

    def get_or_create() -> str:
        found = client.get_experiment_by_name(name)
        if found is not None:
            return found.experiment_id
        location = artifact_root() if _is_local_db(client.tracking_uri) else None
        try:
            return client.create_experiment(name, artifact_location=location)
        except Exception:
            found = client.get_experiment_by_name(name)  # created concurrently by another run
            if found is None:
                raise
            return found.experiment_id

    return with_retries(get_or_create, f"open experiment {name!r}", params, client.tracking_uri)


def check_reachable(client: MlflowClient, params: MlflowParams | None = None) -> None:
    """Fail fast, before logging anything, when the tracking store does not answer.

    Raises:
        RegistryUnavailableError: After ``params.retries`` retries with exponential backoff.
    """
    with_retries(
        lambda: client.search_experiments(max_results=1),
        "reach the tracking server",
        params or MlflowParams(),
        client.tracking_uri,
    )


def with_retries(
    call: Callable[[], T],
    what: str,
    params: MlflowParams,
    uri: str | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> T:
    """Run ``call``, retrying transient failures (connection errors, 5xx) with backoff.

    Errors that retrying cannot fix (a 4xx answer: bad request, not found, already exists) are
    raised at once, unchanged.

    Args:
        call: The MLflow operation.
        what: What the call does, for the error message (``"log the retrain run"``).
        params: ``retries`` and ``backoff_s`` (first delay; doubled after each failure).
        uri: The tracking URI, named in the error.
        sleep: Injected for tests.

    Returns:
        The call's result.

    Raises:
        RegistryUnavailableError: Still failing after every retry.
    """
    delay = params.backoff_s
    for attempt in range(params.retries + 1):
        try:
            return call()
        except Exception as exc:
            if not is_transient(exc):
                raise
            if attempt == params.retries:
                raise RegistryUnavailableError(
                    f"MLflow tracking server {uri or '?'} unreachable: could not {what} after "
                    f"{params.retries + 1} attempt(s) ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0][:200] if str(exc) else ''})"
                ) from exc
            sleep(delay)
            delay *= 2
    raise AssertionError("unreachable")  # pragma: no cover


def is_transient(exc: BaseException) -> bool:
    """True for failures worth retrying: no connection, timeouts, server errors, busy sqlite."""
    import requests

    if isinstance(exc, requests.exceptions.ConnectionError | requests.exceptions.Timeout):
        return True
    if isinstance(exc, ConnectionError | TimeoutError):
        return True
    from mlflow.exceptions import MlflowException

    if isinstance(exc, MlflowException):
        text = str(exc)
        markers = (
            "database is locked",
            "Max retries exceeded",
            "Connection refused",
            "Connection aborted",
            "Read timed out",
            "could not connect to server",
        )
        if any(m in text for m in markers):
            return True
        return getattr(exc, "error_code", "") in (
            "TEMPORARILY_UNAVAILABLE",
            "REQUEST_LIMIT_EXCEEDED",
        )
    return False


def _is_local_db(uri: str) -> bool:
    return uri.startswith(("sqlite:", "postgresql:", "mysql:", "mssql:"))
