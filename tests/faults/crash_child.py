"""Child process of the crash tests: runs an ingest or a registration, and may SIGKILL itself.

Usage::

    python crash_child.py ingest PROJECT_DIR
    python crash_child.py register TRACKING_URI PREDICTOR_DIR METRICS_DIR
    python crash_child.py serve KIND SOCKET_FD

``serve`` is a fork server (what :func:`faults.test_crash.run_child` uses): it imports, once,
every module a job of ``KIND`` needs (:data:`WARM`; an import of mlflow, skops and scikit-learn
costs 10-30 s a process on a loaded 2-core machine), then for each request received on the
``SOCK_SEQPACKET`` socket ``SOCKET_FD`` (a JSON ``{"args", "env"}`` plus the stdout and stderr
file descriptors) forks a fresh child that takes that environment and runs the job exactly as
the plain command does (kill point, ``READY``, exit code), and answers ``{"pid"}`` then
``{"code"}`` (the child's exit code, negative for a signal). Nothing has run in the server
before a fork but imports, in one thread (checked), so every child starts from the state a new
process has after its imports.

``PRLP_FAULT_KILL="<module>:<attribute>:<n>"`` wraps that function so the process kills itself
with SIGKILL on its n-th call (before the call runs): a crash at a precise point, with no
``finally`` block, no atexit handler, no flush. The special attribute ``atomic_path`` of
``prlp.io`` kills *inside* the n-th atomic write, after the temporary file is complete and before
it is renamed onto the target (the worst moment for a writer). ``READY`` is printed (flushed)
once the imports are done, so the parent can time a random kill from the start of the work.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import os
import signal
import socket
import sys
import threading
import traceback
from pathlib import Path

WARM = {
    "ingest": (
        "flows.ingest",
        "prlp.bags.ingest",
        "prlp.bags.sensors",
        "prlp.bags.reader",
        "prefect.context",
        "prefect.client.orchestration",
    ),
    "register": (
        "mlflow",
        "mlflow.artifacts",
        "mlflow.pyfunc",
        "mlflow.store.tracking.sqlalchemy_store",
        "mlflow.store.model_registry.sqlalchemy_store",
        "skops.io",
        "prlp.registry.promotion",
        "prlp.registry.tracking",
        "prlp.registry.pyfunc",
        "prlp.risk.classifier",
        "prlp.features.causal",
    ),
}
"""Modules the fork server imports before its first fork, by job kind."""


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _install_kill(spec: str) -> None:
    module_name, attribute, n = spec.rsplit(":", 2)
    module = importlib.import_module(module_name)
    *owners, name = attribute.split(".")
    owner = module
    for part in owners:
        owner = getattr(owner, part)
    real = getattr(owner, name)
    calls = {"n": 0}
    target = int(n)

    if module_name == "prlp.io" and attribute == "atomic_path":

        @contextlib.contextmanager
        def killing_atomic(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] < target:
                with real(*args, **kwargs) as tmp:
                    yield tmp
                return
            with real(*args, **kwargs) as tmp:
                yield tmp
                _die()  # temp written, not yet renamed

        setattr(owner, name, killing_atomic)
        return

    @functools.wraps(real)  # keeps the signature (Prefect binds task parameters by it)
    def killing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] >= target:
            _die()
        return real(*args, **kwargs)

    setattr(owner, name, killing)


def main(argv: list[str]) -> int:
    """Run one job (see the module docstring)."""
    kind = argv[0]
    if kind == "ingest":
        import flows.ingest as flow_module
    else:
        from prlp.config import MlflowParams, Params
        from prlp.registry.register import register_and_gate
        from prlp.registry.tracking import log_retrain
    spec = os.environ.get("PRLP_FAULT_KILL")
    if spec:
        _install_kill(spec)
    print("READY", flush=True)
    if kind == "ingest":
        summary = flow_module.ingest(argv[1])
        print(
            json.dumps({"ingested": summary.ingested, "quarantined": sorted(summary.quarantined)})
        )
        return 0
    uri, predictor, metrics = argv[1], Path(argv[2]), Path(argv[3])
    params = Params(mlflow=MlflowParams(tracking_uri=uri, retries=1, backoff_s=0.1))
    run = log_retrain(params, metrics, repo=Path.cwd())
    decision = register_and_gate(run.run_id, predictor, metrics, params)
    print(json.dumps({"version": decision.version, "promote": decision.promote}))
    return 0


def serve(kind: str, fd: int) -> int:
    """Fork server loop (see the module docstring); returns the exit code of this process.

    In a forked child the loop returns the job's exit code, so the child leaves through the
    normal interpreter exit (atexit handlers and all) like a plain ``crash_child.py`` process.
    """
    for name in WARM[kind]:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a renamed module: the child imports what it needs
            if exc.name != name:
                raise
    if threading.active_count() != 1:  # a fork would copy a half-held lock of another thread
        raise RuntimeError(f"fork server has threads after imports: {threading.enumerate()}")
    sock = socket.socket(fileno=fd)
    sock.send(b'{"serving": true}')
    while True:
        message, fds, _, _ = socket.recv_fds(sock, 1 << 20, 2)
        if not message:  # the test closed its end
            return 0
        request = json.loads(message)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            sock.close()
            os.dup2(fds[0], 1)
            os.dup2(fds[1], 2)
            for extra in fds:
                os.close(extra)
            os.environ.clear()
            os.environ.update(request["env"])
            try:
                return main(request["args"])
            except SystemExit as exc:
                return exc.code if isinstance(exc.code, int) else 1
            except BaseException:
                traceback.print_exc()
                return 1
        for extra in fds:
            os.close(extra)
        sock.send(json.dumps({"pid": pid}).encode())
        _, status = os.waitpid(pid, 0)
        sock.send(json.dumps({"code": os.waitstatus_to_exitcode(status)}).encode())


if __name__ == "__main__":
    if sys.argv[1] == "serve":
        sys.exit(serve(sys.argv[2], int(sys.argv[3])))
    sys.exit(main(sys.argv[1:]))
