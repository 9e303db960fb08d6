"""MLflow client factory and the retry policy used for every call to the tracking server.

Where the tracking store is, first match wins:

1. ``$MLFLOW_TRACKING_URI``;
2. ``params.mlflow.tracking_uri``;
3. ``sqlite:///<work dir>/mlflow.db`` with artifacts in ``<work dir>/mlartifacts``
   (:func:`prlp.paths.work_dir`, ``.prlp/`` by default). The plain file store is never used.

MLflow's own HTTP layer retries too (``MLFLOW_HTTP_REQUEST_MAX_RETRIES``, default 7 with backoff
factor 2: several minutes against a dead server). :func:`configure_environment` lowers it to one
retry and each request's timeout to ``params.mlflow.request_timeout_s``, unless the user set those
variables, so that the visible policy is ours: ``params.mlflow.retries`` attempts after the
first, waiting ``backoff_s``, then twice that, and so on, then one
:class:`RegistryUnavailableError` naming the server.

A server that accepts connections but never answers (hung, or a port held by something else)
would still cost every attempt a full request timeout. :func:`check_reachable`, run before
anything is logged or loaded, therefore probes an HTTP server's ``/health`` with
``params.mlflow.probe_timeout_s``: no answer in that time fails at once, without retries.
"""

from __future__ import annotations

import math
import os
import time
import urllib.error
import urllib.request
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
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
    "MLFLOW_ENABLE_ASYNC_LOGGING": "false",
}


class RegistryUnavailableError(PRLPError):
    """The tracking server could not be reached after every retry."""


def configure_environment(params: MlflowParams | None = None) -> None:
    """Set MLflow environment defaults (telemetry off, short HTTP retries); user values win.

    Args:
        params: ``request_timeout_s`` becomes ``MLFLOW_HTTP_REQUEST_TIMEOUT`` (whole seconds).
    """
    defaults = dict(_ENV_DEFAULTS)
    if params is not None:
        defaults["MLFLOW_HTTP_REQUEST_TIMEOUT"] = str(max(1, math.ceil(params.request_timeout_s)))
    for key, value in defaults.items():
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
    configure_environment(params)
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

    An HTTP server is first probed at ``/health`` (see the module docstring): refused
    connections are retried, a server that accepts but does not answer within
    ``probe_timeout_s`` fails at once.

    Raises:
        RegistryUnavailableError: After ``params.retries`` retries with exponential backoff, or
            at once when the server accepts connections but does not answer.
    """
    params = params or MlflowParams()
    uri = client.tracking_uri
    if uri.startswith(("http://", "https://")):
        with_retries(
            lambda: probe_health(uri, params.probe_timeout_s),
            "reach the tracking server",
            params,
            uri,
        )
    with_retries(
        lambda: client.search_experiments(max_results=1),
        "reach the tracking server",
        params,
        uri,
    )


def probe_health(uri: str, timeout_s: float) -> None:
    """GET ``<uri>/health``: any HTTP answer is an answer; refusals raise ConnectionError.

    Raises:
        RegistryUnavailableError: The server accepted the connection but sent nothing back
            within ``timeout_s`` (not worth retrying: each try would wait as long again).
        ConnectionError: Nothing listens (retried by :func:`with_retries`).
    """
    url = uri.rstrip("/") + "/health"
    try:
        with urllib.request.urlopen(url, timeout=timeout_s):
            return
    except urllib.error.HTTPError:
        return  # it answered (an auth proxy or an older server may refuse /health)
    except TimeoutError as exc:
        raise _no_answer(uri, timeout_s) from exc
    except urllib.error.URLError as exc:
        if isinstance(exc.reason, TimeoutError):
            raise _no_answer(uri, timeout_s) from exc
        raise ConnectionError(f"{url}: {exc.reason}") from exc
    except OSError as exc:  # reset by peer, closed without an answer
        raise ConnectionError(f"{url}: {exc}") from exc


def _no_answer(uri: str, timeout_s: float) -> RegistryUnavailableError:
    return RegistryUnavailableError(
        f"MLflow tracking server {uri} unreachable: it accepts connections but did not answer "
        f"/health within {timeout_s:g} s (probe_timeout_s)"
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
