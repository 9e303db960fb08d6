"""Child process of the crash tests: runs an ingest or a registration, and may SIGKILL itself.

Usage::

    python crash_child.py ingest PROJECT_DIR
    python crash_child.py register TRACKING_URI PREDICTOR_DIR METRICS_DIR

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
import sys
from pathlib import Path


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
        from prlp.registry.promotion import register_and_gate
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


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
