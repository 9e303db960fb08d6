"""The promotion gate's mutex, stored in the MLflow registry itself.

Two retrains finishing together would otherwise lose an update (both compare with the old
champion, the worse one writes last), so :func:`prlp.registry.promotion.gate_version` runs its
read-decide-write section under :class:`RegistryLock`. Acquiring it creates the registered model
``prlp-gate-lock``, which the store's unique name constraint lets exactly one client do, whether
the clients are threads, processes or machines sharing the tracking server (sqlite or PostgreSQL
behind it, or direct database URIs). A file lock would only serialize one machine, and a
PostgreSQL advisory lock is out of reach of clients that talk HTTP to the server. The lock
carries its owner and an expiry; a holder that crashed is taken over after ``lock_ttl_s`` (at
once when it was a process of this host that no longer exists). The holder renews its lease
before each group of writes (:meth:`RegistryLock.renew`), which also fences it: a holder that
overran its lease and was taken over stops there instead of writing beside the new holder.
"""

from __future__ import annotations

import contextlib
import os
import random
import socket
import time
import uuid
from typing import TYPE_CHECKING

from prlp.config import MlflowParams
from prlp.errors import PRLPError
from prlp.registry.client import with_retries

if TYPE_CHECKING:
    from mlflow import MlflowClient

__all__ = ["LOCK_MODEL", "GateLockLostError", "GateLockTimeoutError", "RegistryLock"]

LOCK_MODEL = "prlp-gate-lock"


class GateLockTimeoutError(PRLPError):
    """Another promotion held the gate lock for longer than the timeout."""


class GateLockLostError(PRLPError):
    """The gate overran its lease and another promotion took the lock over."""


class RegistryLock:
    """Cross-process, cross-machine mutex stored in the MLflow registry (see module docstring).

    Args:
        client: MLflow client.
        params: ``lock_timeout_s`` (how long to wait), ``lock_ttl_s`` (when a lock is stale).
        name: Registered-model name used as the lock.
    """

    def __init__(self, client: MlflowClient, params: MlflowParams, name: str = LOCK_MODEL) -> None:
        self.client = client
        self.params = params
        self.name = name
        self.token = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"

    def __enter__(self) -> RegistryLock:
        self.acquire()
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        if exc_type is None:
            self.release()
            return
        with contextlib.suppress(Exception):  # keep the original error; the TTL frees the lock
            self.release()

    def acquire(self) -> None:
        """Wait until this client holds the lock.

        Raises:
            GateLockTimeoutError: Still held by someone else after ``lock_timeout_s``.
        """
        from mlflow.exceptions import MlflowException

        deadline = time.monotonic() + self.params.lock_timeout_s
        while True:
            expires = time.time() + self.params.lock_ttl_s
            try:
                with_retries(
                    lambda e=expires: self.client.create_registered_model(
                        self.name,
                        tags={"owner": self.token, "expires_at": f"{e:.3f}"},
                        description="Held while the PRLP promotion gate runs. Safe to delete "
                        "when its expires_at (unix time) has passed.",
                    ),
                    "take the gate lock",
                    self.params,
                    self.client.tracking_uri,
                )
                return
            except MlflowException as exc:
                # A lost race shows as ALREADY_EXISTS, or as DOES_NOT_EXIST when the store's
                # read-back after its IntegrityError finds the winner already released.
                if exc.error_code not in ("RESOURCE_ALREADY_EXISTS", "RESOURCE_DOES_NOT_EXIST"):
                    raise
            holder = self._holder()
            if holder is not None and (
                float(holder.get("expires_at", "0")) < time.time()
                or _dead_local_owner(holder.get("owner", ""))
            ):
                self._delete()  # stale: its owner died or overran the TTL
                continue
            if time.monotonic() > deadline:
                owner = holder.get("owner", "?") if holder else "?"
                raise GateLockTimeoutError(
                    f"promotion gate lock {self.name!r} on {self.client.tracking_uri} still held "
                    f"by {owner} after {self.params.lock_timeout_s:g} s"
                )
            time.sleep(0.05 + random.random() * 0.2)

    def renew(self) -> None:
        """Fence a write: check this client still holds the lock and extend its lease.

        Called before each group of registry writes of the gate, so a holder that overran
        ``lock_ttl_s`` (and was taken over as stale) stops before it writes, instead of
        racing the new holder.

        Raises:
            GateLockLostError: Another client holds the lock now (or nobody does).
        """
        holder = self._holder()
        if holder is None or holder.get("owner") != self.token:
            owner = holder.get("owner", "?") if holder else "nobody"
            raise GateLockLostError(
                f"promotion gate lock {self.name!r} on {self.client.tracking_uri} is held by "
                f"{owner}, not by this gate (it overran lock_ttl_s={self.params.lock_ttl_s:g} s "
                "and was taken over): nothing more is written; gate the version again"
            )
        expires = time.time() + self.params.lock_ttl_s
        with_retries(
            lambda: self.client.set_registered_model_tag(self.name, "expires_at", f"{expires:.3f}"),
            "renew the gate lock",
            self.params,
            self.client.tracking_uri,
        )

    def release(self) -> None:
        """Drop the lock if this client still owns it."""
        holder = self._holder()
        if holder is not None and holder.get("owner") == self.token:
            self._delete()

    def _holder(self) -> dict[str, str] | None:
        from mlflow.exceptions import MlflowException

        try:
            return dict(self.client.get_registered_model(self.name).tags)
        except MlflowException as exc:
            if exc.error_code == "RESOURCE_DOES_NOT_EXIST":
                return None
            raise

    def _delete(self) -> None:
        from mlflow.exceptions import MlflowException

        try:
            self.client.delete_registered_model(self.name)
        except MlflowException as exc:
            if exc.error_code != "RESOURCE_DOES_NOT_EXIST":
                raise


def _dead_local_owner(token: str) -> bool:
    """Whether a lock token (``host:pid:nonce``) names a process of this host that is gone.

    A retrain killed inside the gate would otherwise block the next one for ``lock_ttl_s``.
    """
    host, _, rest = token.partition(":")
    pid = rest.partition(":")[0]
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False
