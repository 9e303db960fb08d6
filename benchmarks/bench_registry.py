"""Time to fail against a tracking server that accepts connections but never answers.

A socket that listens (the kernel completes the TCP handshake) but never reads or writes, like a
hung server or a port held by something else. Measured: ``check_reachable`` with the default
``mlflow`` params (``probe_timeout_s`` /health probe, then no retries on a timeout), beside a
port where nothing listens (refused: ``retries`` with backoff), and, with ``--baseline``, the
old path (no probe: ``search_experiments`` with MLflow's request timeout 30 s and one HTTP retry,
under our 3 retries; issue 17 measured 249 s).

    .venv/bin/python benchmarks/bench_registry.py [--baseline]
"""

from __future__ import annotations

import argparse
import os
import socket
import time


def _timed(call) -> tuple[float, str]:
    start = time.perf_counter()
    try:
        call()
    except Exception as exc:  # the failure is what is measured
        return time.perf_counter() - start, f"{type(exc).__name__}: {str(exc)[:110]}"
    return time.perf_counter() - start, "no error (unexpected)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", action="store_true", help="also time the old path")
    args = parser.parse_args()
    os.environ.pop("MLFLOW_TRACKING_URI", None)
    from prlp.config import MlflowParams
    from prlp.registry.client import check_reachable, make_client, with_retries

    with socket.socket() as silent, socket.socket() as closed:
        silent.bind(("127.0.0.1", 0))
        silent.listen(64)
        closed.bind(("127.0.0.1", 0))  # bound, not listening: connections are refused
        rows = []
        for label, port in (
            ("silent", silent.getsockname()[1]),
            ("refused", closed.getsockname()[1]),
        ):
            params = MlflowParams(tracking_uri=f"http://127.0.0.1:{port}")
            client = make_client(params)
            rows.append(
                (
                    label,
                    "probe (default params)",
                    *_timed(lambda c=client, p=params: check_reachable(c, p)),
                )
            )
        if args.baseline:
            port = silent.getsockname()[1]
            os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] = "30"
            params = MlflowParams(tracking_uri=f"http://127.0.0.1:{port}")
            client = make_client(params)
            rows.append(
                (
                    "silent",
                    "old: no probe, timeout 30 s",
                    *_timed(
                        lambda: with_retries(
                            lambda: client.search_experiments(max_results=1), "reach", params, port
                        )
                    ),
                )
            )
    print(f"{'server':8} {'path':30} {'seconds':>8}  outcome")
    for label, path, seconds, outcome in rows:
        print(f"{label:8} {path:30} {seconds:8.1f}  {outcome}")


if __name__ == "__main__":
    main()
