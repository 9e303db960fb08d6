"""Support for the registry tests: real MLflow servers, metrics fixtures, a small predictor.

No tests here. ``StandInPredictor`` has the ``RiskPredictor`` interface (``predict(features)``,
``save(dir)``, ``load(dir)``) with a real scikit-learn SVM inside; it is used where the test is
about the registry, not about the model.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from prlp import LEVELS

VENV_BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerExitedError(RuntimeError):
    """The server process ended before it answered (for example, its port was taken)."""


def wait_http(url: str, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ServerExitedError(f"process exited with {proc.returncode} before {url} answered")
        try:
            with urllib.request.urlopen(url, timeout=2) as resp:
                if resp.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    raise TimeoutError(f"{url} did not answer within {timeout} s")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def server_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false",
        MLFLOW_DISABLE_TELEMETRY="true",
        PYTHONPATH=f"{TESTS}{os.pathsep}{env.get('PYTHONPATH', '')}",
        PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}",  # mlflow serve execs `uvicorn`
    )
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def start_server(backend_uri: str, root: Path) -> tuple[subprocess.Popen, str]:
    """Launch ``mlflow server`` on a free 127.0.0.1 port (not waiting); returns (process, URL)."""
    port = free_port()
    with (root / f"server-{port}.log").open("wb") as log:
        proc = subprocess.Popen(
            [str(VENV_BIN / "mlflow"), "server", "--backend-store-uri", backend_uri,
             "--artifacts-destination", str(root / "mlartifacts"), "--host", "127.0.0.1",
             "--port", str(port), "--workers", "1"],
            stdout=log, stderr=subprocess.STDOUT, env=server_env(), cwd=root,
            start_new_session=True,
        )  # fmt: skip
    return proc, f"http://127.0.0.1:{port}"


def up(
    start: Callable[[], tuple[subprocess.Popen, str]],
    health: str = "/health",
    timeout: float = 90.0,
    attempts: int = 3,
    started: tuple[subprocess.Popen, str] | None = None,
) -> tuple[subprocess.Popen, str]:
    """Start a server with ``start`` (or take the ``started`` one) and wait for ``health``.

    A free port is chosen before the server binds it, so another process can take it in
    between; the server then exits at start-up and is started again on a new port (at most
    ``attempts`` starts; a server that keeps exiting fails with the last start's error).
    """
    proc, url = started if started is not None else start()
    for attempt in range(1, attempts + 1):
        try:
            wait_http(f"{url}{health}", proc, timeout)
            return proc, url
        except ServerExitedError:
            stop(proc)
            if attempt == attempts:
                raise
            proc, url = start()
        except BaseException:
            stop(proc)
            raise
    raise AssertionError("unreachable")


@contextlib.contextmanager
def mlflow_server(backend_uri: str, root: Path) -> Iterator[str]:
    """An ``mlflow server`` on a free 127.0.0.1 port; yields its URL."""
    proc, url = up(lambda: start_server(backend_uri, root))
    try:
        yield url
    finally:
        stop(proc)


DATASETS = ("kitti", "vci-dut")
"""The default ``params.datasets``: the gate requires a candidate to report both."""


def naming(datasets=DATASETS, ok: bool = True) -> dict:
    """A ``metrics/clustering.json``-like mapping: K, the four levels and the naming verdict."""
    return {
        ds: {
            "k": 4,
            "levels": {level: {"cluster": i, "ttc": 10.0 - i} for i, level in enumerate(LEVELS)},
            "naming": {"ok": ok, "missing": [] if ok else ["Alert"], "rule": "test"},
        }
        for ds in datasets
    }


def gate_metrics(
    dangerous: float,
    alert: float,
    accuracy: float,
    datasets=DATASETS,
    false_warning: float = 0.05,
    **kw,
):
    """``GateMetrics`` of :func:`risk_metrics` with confirmed level names."""
    from prlp.registry.gate import GateMetrics

    return GateMetrics.from_risk_metrics(
        risk_metrics(dangerous, alert, accuracy, datasets, false_warning),
        clustering=naming(datasets),
        **kw,
    )


def risk_metrics(
    dangerous: float,
    alert: float,
    accuracy: float,
    datasets=DATASETS,
    false_warning: float = 0.05,
) -> dict:
    labels = list(LEVELS)
    return {
        ds: {
            "accuracy": accuracy,
            "false_warning": false_warning,
            "labels": labels,
            "confusion": [[100, 10, 0, 0], [10, 100, 10, 0], [0, 10, 200, 10], [0, 0, 10, 300]],
            "error": {
                "Independently Safe": 0.09,
                "Jointly Safe": 0.16,
                "Dangerous": dangerous,
                "Alert": alert,
            },
            "baselines": WEAK_BASELINES,
        }
        for ds in datasets
    }


WEAK_BASELINES = {
    name: {"accuracy": 0.0, "error": {"Dangerous": 1.0, "Alert": 1.0}}
    for name in ("cv", "persistence")
}
"""Baselines every candidate of :func:`risk_metrics` beats (their checks are not the subject)."""


def write_metrics_dir(path: Path, risk: dict, naming_ok: bool = True) -> Path:
    """The four metrics files for every dataset of ``risk`` (level names confirmed or not)."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "risk.json").write_text(json.dumps(risk))
    (path / "trajectory.json").write_text(
        json.dumps(
            {
                ds: {
                    "t_pred": 3,  # the horizon of make_predictor()
                    "ade": {
                        "lstm": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
                        "cv": [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9],
                    },
                    "fde": {"lstm": [0.1, 0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.5]},
                }
                for ds in risk
            }
        )
    )
    (path / "clustering.json").write_text(
        json.dumps(
            {
                ds: {
                    "k": 4,
                    "aic": {"2": 10.0, "3": 8.0},
                    "bic": {"2": 11.0, "3": 9.5},
                    "silhouette": {"kpca_kmc": 0.41, "sc": 0.38},
                    "levels": {level: {"cluster": i, "x": 1.0} for i, level in enumerate(LEVELS)},
                    "naming": {
                        "ok": naming_ok,
                        "missing": [] if naming_ok else ["Alert"],
                        "rule": "test",
                    },
                }
                for ds in risk
            }
        )
    )
    (path / "classifier.json").write_text(
        json.dumps(
            {
                ds: {
                    "all": {
                        "linear": {"accuracy": 0.8, "obs_per_s": 1e5},
                        "gaussian": {"accuracy": 0.9, "obs_per_s": 3e4},
                    },
                    "ttc": {"linear": {"accuracy": 0.7, "obs_per_s": 2e5}},
                    "operating_point": {
                        "dangerous_bias": 2.0,
                        "risky_bias": 0.5,
                        "met": True,
                        "calibration": {"miss": {"Dangerous": 0.03, "Alert": 0.1}, "n": 10},
                    },
                }
                for ds in risk
            }
        )
    )
    return path


def make_predictor(seed: int = 0, lstm: bool = True):
    """A small real ``RiskPredictor``: 1-epoch LSTM (or CV) + Gaussian SVM on synthetic tracks."""
    from prlp.config import TrajectoryParams
    from prlp.predictor import STATE, RiskPredictor
    from prlp.risk.classifier import LevelClassifier, make_svm
    from prlp.risk.synthetic import crossing_features
    from prlp.trajectory import ConstantVelocityPredictor

    features = crossing_features(8, frames=20, seed=seed, dataset="kitti")
    states = features[list(STATE)].to_numpy(dtype=float)
    dist = np.hypot(states[:, 0], states[:, 1])
    ttc = states[:, 4]
    level = np.select([dist > 20, ttc > 6, ttc > 3], [0, 1, 2], 3)
    pipeline = make_svm("gaussian", 10.0, 5, seed).fit(states, np.asarray(LEVELS)[level])
    phi_all = LevelClassifier(pipeline, "gaussian", STATE)
    if lstm:
        from prlp.trajectory import fit_lstm

        tp = TrajectoryParams(t_pred=3, epochs=1, hidden_size=8, batch_size=64, folds=2)
        trajectory = fit_lstm(features, tp, seed)
    else:
        trajectory = ConstantVelocityPredictor(t_pred=3, fps=6.5, input_columns=("x", "y"))
    return RiskPredictor(trajectory, phi_all), features
