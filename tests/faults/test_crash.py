"""Crash safety: SIGKILL the ingest flow and the model registration at several points, rerun.

Each kill is a real ``SIGKILL`` of a child process (:mod:`faults.crash_child`), either at an
instrumented point (the n-th call of a function, or inside the n-th atomic write after the
temporary file is complete) or after a seeded random delay. After every kill: no partial
Parquet file, no half-registered model, no champion change; the rerun then gives exactly the
outputs of an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from faults.corpus import copy_bag, truncate

CHILD = Path(__file__).with_name("crash_child.py")
TESTS = Path(__file__).resolve().parents[1]
REPO = TESTS.parent
SEED = 11


def child_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), env.get("PYTHONPATH", "")])
    env.update(
        MLFLOW_DISABLE_TELEMETRY="true",
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_LOGGING_LEVEL="WARNING",
    )
    env.pop("PRLP_FAULT_KILL", None)
    env.update(extra)
    return env


class ForkServer:
    """``crash_child.py serve KIND``: one process that imports once and forks a child per job.

    A plain child spends most of its life importing (mlflow, skops, scikit-learn, torch: 10-30 s
    a process on a loaded 2-core machine) before it reaches the first kill point; forked from a
    server that has done only those imports, each child is still a separate process that is
    SIGKILLed for real, in a few seconds. ``env`` is the environment of the server and the base
    of every child's (settings read at import time, e.g. Prefect's, must be right already).
    """

    def __init__(self, kind: str, env: dict[str, str], log: Path) -> None:
        self.env = env
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.sock = ours
        self.log = log
        with log.open("wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, str(CHILD), "serve", kind, str(theirs.fileno())],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                env=env,
                cwd=REPO,
                pass_fds=[theirs.fileno()],
            )
        theirs.close()
        self.sock.settimeout(600)
        assert self._receive() == {"serving": True}

    def _receive(self) -> dict:
        message = self.sock.recv(1 << 16)
        if not message:
            raise RuntimeError(f"fork server exited: {self.log.read_text()[-3000:]}")
        return json.loads(message)

    def close(self) -> None:
        """Stop the server (it holds no state worth an orderly exit: only imports)."""
        self.sock.close()
        self.proc.kill()
        self.proc.wait()

    def __enter__(self) -> ForkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self, args: list[str], extra: dict[str, str], kill_after_s: float | None) -> dict:
        """Run one job in a forked child (environment ``env`` + ``extra``); see run_child."""
        read_end, write_end = os.pipe()
        with tempfile.TemporaryFile() as err, os.fdopen(read_end, "r") as stdout:
            request = json.dumps({"args": args, "env": {**self.env, **extra}}).encode()
            socket.send_fds(self.sock, [request], [write_end, err.fileno()])
            os.close(write_end)
            pid = self._receive()["pid"]
            line = stdout.readline()
            started = time.monotonic()
            killed_by_us = False
            answer = None
            if line.strip() == "READY" and kill_after_s is not None:
                self.sock.settimeout(kill_after_s)
                try:
                    answer = self._receive()
                except TimeoutError:
                    os.kill(pid, signal.SIGKILL)  # not reaped yet: no answer sent
                    killed_by_us = True
                self.sock.settimeout(600)
            if answer is None:
                answer = self._receive()
            out = stdout.read()
            err.seek(0)
            stderr = err.read().decode(errors="replace")
        code = answer["code"]
        return {
            "ready": line.strip() == "READY",
            "code": code,
            "killed": code == -signal.SIGKILL,
            "killed_by_us": killed_by_us,
            "seconds": time.monotonic() - started,
            "stdout": out,
            "stderr": stderr[-3000:],
        }


def run_child(
    server: ForkServer, args: list[str], extra: dict[str, str], kill_after_s: float | None = None
) -> dict:
    """Run a child job; with ``kill_after_s``, SIGKILL it that long after it printed READY."""
    return server.run(args, extra, kill_after_s)


def assert_no_partial_parquet(root: Path) -> list[Path]:
    """Every visible Parquet file under ``root`` reads; return hidden temp leftovers."""
    leftovers = []
    for path in root.rglob("*.parquet"):
        if path.name.startswith("."):
            leftovers.append(path)
            continue
        pq.read_table(path)  # raises on a partial file
    return leftovers


def _report(key: str, value: object) -> None:
    from faults.test_bad_bags import _report as report

    report(key, value)


# ----------------------------------------------------------------------------- ingest


@pytest.fixture(scope="module")
def crash_bags(corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("crash-bags")
    copy_bag(corpus.bases["ros1"], out / "a.bag")
    copy_bag(corpus.bases["mcap"], out / "b.mcap")
    truncate(corpus.bases["sqlite3"], out / "c.sqlite3", 0.5)
    shutil.copy(corpus.sensors, out / "sensors.yaml")
    return out


def _project(root: Path, bags: Path) -> Path:
    landing = root / "data" / "landing"
    landing.mkdir(parents=True)
    for bag in bags.iterdir():
        copy_bag(bag, landing / bag.name)
    (root / "params.yaml").write_text(
        "orchestration:\n  dvc_add: false\n  retry_delay_s: 0.1\n  task_runner: sequential\n"
    )
    return root


def _state(root: Path) -> dict:
    """Everything the ingest produces, machine-independent (no times).

    Hidden ``.<name>.<random>.<suffix>`` files are the temporaries of an atomic write killed
    before its rename: complete but never renamed, never read; they are counted, not compared.
    """
    from prlp.bags.partitions import collect_tracks
    from prlp.bags.reader import bag_id

    data = root / "data"
    tracks = collect_tracks(data / "interim")
    tracks = tracks.sort_values(["bag_id", "track_id", "frame"]).reset_index(drop=True)
    manifest = pd.read_parquet(data / "interim" / "manifest.parquet")
    manifest = manifest.sort_values("name").reset_index(drop=True)
    manifest["error"] = manifest["error"].str.replace(str(root), "<project>")  # paths differ
    folders = {
        f: sorted(
            (p.name, bag_id(p) if not p.name.endswith((".json", ".yaml")) else "")
            for p in (data / f).iterdir()
            if not p.name.startswith(".")
        )
        for f in ("raw", "quarantine", "landing")
        if (data / f).exists()
    }
    errors = {
        p.name: json.loads(p.read_text())["error"].replace(str(root), "<project>")
        for p in (data / "quarantine").glob("*.json")
        if not p.name.startswith(".")
    }
    return {"tracks": tracks, "manifest": manifest, "folders": folders, "errors": errors}


def _same(a: dict, b: dict) -> None:
    pd.testing.assert_frame_equal(a["tracks"], b["tracks"])
    pd.testing.assert_frame_equal(a["manifest"], b["manifest"])
    assert a["folders"] == b["folders"]
    assert a["errors"] == b["errors"]


INGEST_KILLS = (
    ("flows.ingest:ingest_one.fn:2", "at the 2nd bag task"),
    ("prlp.io:atomic_path:1", "inside the 1st atomic write (a tracks partition)"),
    ("prlp.io:atomic_path:3", "inside the 3rd atomic write (error file)"),
    ("flows.bagstore:write_error:1", "after the partitions, before the error file"),
    ("prlp.bags.partitions:PartitionStore.commit:1", "before the manifest commit"),
    ("flows.bagstore:move:2", "between two bag moves"),
)


CORE_INGEST = (INGEST_KILLS[1], INGEST_KILLS[5])


@pytest.fixture(scope="module")
def ingest_server(prefect_harness, tmp_path_factory):
    """The fork server of the ingest children, on the session's Prefect API."""
    from prefect.settings import PREFECT_API_URL

    env = child_env(PREFECT_API_URL=str(PREFECT_API_URL.value()))
    with ForkServer("ingest", env, tmp_path_factory.mktemp("fork-ingest") / "server.log") as s:
        yield s


@pytest.fixture(scope="module")
def ingest_reference(ingest_server, crash_bags, tmp_path_factory):
    """The uninterrupted ingest (a child, as the killed ones): its duration and its outputs."""
    clean = _project(tmp_path_factory.mktemp("clean"), crash_bags)
    reference = run_child(ingest_server, ["ingest", str(clean)], {})
    assert reference["code"] == 0, reference["stderr"]
    expected = _state(clean)
    assert {n for n, _ in expected["folders"]["raw"]} >= {"a.bag", "b.mcap"}
    return reference["seconds"], expected


def test_ingest_killed_at_core_points_reruns_to_the_uninterrupted_result(
    ingest_server, ingest_reference, crash_bags, tmp_path
):
    _ingest_kills(
        ingest_server, ingest_reference, crash_bags, tmp_path, CORE_INGEST, 1, "ingest_crash_core"
    )


@pytest.mark.slow
def test_ingest_killed_anywhere_reruns_to_the_uninterrupted_result(
    ingest_server, ingest_reference, crash_bags, tmp_path
):
    _ingest_kills(
        ingest_server, ingest_reference, crash_bags, tmp_path, INGEST_KILLS, 2, "ingest_crash"
    )


def _ingest_kills(server, reference, crash_bags, tmp_path, kills, n_random: int, key: str) -> None:
    from flows.ingest import ingest

    reference_s, expected = reference
    rng = np.random.default_rng(SEED)
    random_points = [float(x) for x in rng.uniform(0.1, 0.9, n_random) * reference_s]
    points = [(spec, why, None) for spec, why in kills]
    points += [(None, f"random at {s:.2f} s", s) for s in random_points]
    results = []
    for i, (spec, why, delay) in enumerate(points):
        root = _project(tmp_path / f"kill{i}", crash_bags)
        extra = {"PRLP_FAULT_KILL": spec} if spec else {}
        crashed = run_child(server, ["ingest", str(root)], extra, kill_after_s=delay)
        interrupted = crashed["killed"]
        if spec:
            assert interrupted, (why, crashed["code"], crashed["stderr"])
        leftovers = assert_no_partial_parquet(root)
        leftovers += [p for p in (root / "data").rglob(".*.json") if p.is_file()]
        # nothing lost while down: every bag is in landing, raw or quarantine
        names = set()
        for folder in ("landing", "raw", "quarantine"):
            if (root / "data" / folder).exists():
                names |= {p.name for p in (root / "data" / folder).iterdir()}
        assert names >= {"a.bag", "b.mcap", "c.sqlite3"}, (why, names)
        summary = ingest(str(root))  # the rerun, in this process (same Prefect API)
        assert summary is not None
        _same(_state(root), expected)
        # the rerun removed every temporary the kill left (only the lock file is hidden)
        hidden = [p for p in (root / "data").rglob(".*") if p.name != ".ingest.lock"]
        assert not hidden, (why, hidden)
        results.append({"point": why, "interrupted": interrupted, "temp_leftovers": len(leftovers)})
    assert sum(r["interrupted"] for r in results) >= len(kills)
    _report(
        key,
        {
            "points_tried": len(results),
            "interrupted": sum(r["interrupted"] for r in results),
            "recovered": len(results),
            "details": results,
        },
    )


# ----------------------------------------------------------------------------- registration


def registry_invariants(uri: str) -> dict:
    """Check the registry: champions complete, registered bundles complete; return a summary."""
    from mlflow import MlflowClient

    from prlp.registry.models import CLASSIFIER, MODEL_NAMES, RISK
    from prlp.registry.promotion import CHAMPION, version_by_alias

    client = MlflowClient(tracking_uri=uri, registry_uri=uri)
    versions = {
        name: {str(v.version): v for v in client.search_model_versions(f"name='{name}'")}
        for name in MODEL_NAMES
    }
    for mv in versions[RISK].values():
        if mv.tags.get("prlp.status") != "registered":
            continue
        for comp in (CLASSIFIER,):
            linked = mv.tags.get(f"prlp.version.{comp}")
            assert linked in versions[comp], f"{RISK} v{mv.version} links a missing {comp}"
            other = versions[comp][linked]
            assert other.tags.get("prlp.bundle") == mv.tags.get("prlp.bundle")
            assert other.tags.get("prlp.status") == "registered"
    champ = version_by_alias(client, RISK, CHAMPION)
    if champ is not None:
        assert champ.tags.get("prlp.status") == "registered", "champion is half-registered"
        assert champ.tags.get("prlp.gate.decision") == "promoted"
    pending = sum(
        mv.tags.get("prlp.status") != "registered" for vs in versions.values() for mv in vs.values()
    )
    return {"champion": str(champ.version) if champ else None, "pending": pending}


REGISTER_KILLS = (
    ("mlflow:MlflowClient.create_logged_model:2", "while logging the 2nd model"),
    ("mlflow:MlflowClient.create_model_version:2", "between the versions of one bundle"),
    ("mlflow:MlflowClient.set_model_version_tag:1", "before the bundle is marked registered"),
    ("prlp.registry.lock:RegistryLock.acquire:1", "before the gate"),
    ("mlflow:MlflowClient.set_registered_model_alias:2", "between challenger/champion aliases"),
)


MID_PROMOTION = (
    "mlflow:MlflowClient.set_registered_model_alias:4",
    "mid-promotion of a better model (components moved, prlp-risk not)",
)
CORE_REGISTER = (REGISTER_KILLS[1],)


@pytest.fixture(scope="module")
def register_server(tmp_path_factory):
    """The fork server of the registration children (each request names its store and home)."""
    log = tmp_path_factory.mktemp("fork-register") / "server.log"
    with ForkServer("register", child_env(), log) as server:
        yield server


def test_registration_killed_at_core_points_leaves_no_half_model_nor_new_champion(
    register_server, registry_setup, tmp_path
):
    _register_kills(
        register_server, registry_setup, tmp_path, CORE_REGISTER, 0, "registration_crash_core"
    )


@pytest.mark.slow
def test_registration_killed_anywhere_never_leaves_a_half_model_or_a_new_champion(
    register_server, registry_setup, tmp_path
):
    _register_kills(
        register_server, registry_setup, tmp_path, REGISTER_KILLS, 2, "registration_crash"
    )


def _register_kills(server, registry_setup, tmp_path, kills, n_random: int, key: str) -> None:
    from prlp.config import MlflowParams, Params
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    _, predictor, good, better, worse = registry_setup
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    env = {"PRLP_HOME": str(tmp_path / "home"), "MLFLOW_TRACKING_URI": uri}
    old_home = os.environ.get("PRLP_HOME")
    os.environ["PRLP_HOME"] = str(tmp_path / "home")
    params = Params(mlflow=MlflowParams(tracking_uri=uri, retries=1, backoff_s=0.1))
    old_uri = os.environ.pop("MLFLOW_TRACKING_URI", None)
    try:
        first = register_and_gate(
            log_retrain(params, good, repo=REPO).run_id, predictor, good, params
        )
        assert first.promote and str(first.version) == "1"
        if n_random:  # the uninterrupted run times the random kills: same process as they
            reference = run_child(server, ["register", uri, str(predictor), str(worse)], env)
            assert reference["code"] == 0, reference["stderr"]
            answer = json.loads(reference["stdout"].splitlines()[-1])
            answer = (str(answer["version"]), answer["promote"])
        else:
            ref = register_and_gate(
                log_retrain(params, worse, repo=REPO).run_id, predictor, worse, params
            )
            reference, answer = {"seconds": 0.0}, (str(ref.version), ref.promote)
        assert answer == ("2", False)
        assert registry_invariants(uri)["champion"] == "1"
        rng = np.random.default_rng(SEED)
        randoms = [float(x) for x in rng.uniform(0.05, 0.95, n_random) * reference["seconds"]]
        points = [(spec, why, None, worse) for spec, why in kills]
        points += [(None, f"random at {s:.2f} s", s, worse) for s in randoms]
        # a candidate the gate would promote, killed in the middle of the promotion
        points.append((*MID_PROMOTION, None, better))
        results = []
        for spec, why, delay, metrics in points:
            extra = {"PRLP_FAULT_KILL": spec} if spec else {}
            crashed = run_child(
                server, ["register", uri, str(predictor), str(metrics)], {**env, **extra}, delay
            )
            if spec:
                assert crashed["killed"], (why, crashed["code"], crashed["stderr"])
            state = registry_invariants(uri)
            if metrics is worse:
                assert state["champion"] == "1", f"champion changed after a kill {why}"
            # rerun to completion: the same decision as the uninterrupted run
            run = log_retrain(params, metrics, repo=REPO)
            decision = register_and_gate(run.run_id, predictor, metrics, params)
            assert decision.promote is (metrics is better), (why, decision.reason)
            after = registry_invariants(uri)
            assert after["champion"] == (str(decision.version) if metrics is better else "1")
            results.append(
                {"point": why, "interrupted": crashed["killed"], "pending_left": state["pending"]}
            )
        assert sum(r["interrupted"] for r in results) >= len(kills) + 1
    finally:
        if old_home is None:
            os.environ.pop("PRLP_HOME", None)
        else:
            os.environ["PRLP_HOME"] = old_home
        if old_uri is not None:
            os.environ["MLFLOW_TRACKING_URI"] = old_uri
    _report(
        key,
        {
            "points_tried": len(results),
            "interrupted": sum(r["interrupted"] for r in results),
            "recovered": len(results),
            "details": results,
        },
    )
