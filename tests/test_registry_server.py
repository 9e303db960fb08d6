"""Registry integration against real ``mlflow server`` processes (sqlite and PostgreSQL backends).

One server per backend for the whole module (start-up is the expensive part); the models of a
small real ``RiskPredictor`` are logged once and re-registered with different gate metrics.
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import threading
import time
import urllib.request
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_registry_support import (
    REPO,
    free_port,
    gate_metrics,
    make_predictor,
    risk_metrics,
    server_env,
    start_server,
    stop,
    up,
    write_metrics_dir,
)

from prlp.config import GateParams, MlflowParams, Params
from prlp.errors import PRLPError
from prlp.registry.client import RegistryUnavailableError, make_client
from prlp.registry.model_files import ModelParts
from prlp.registry.models import CLASSIFIER, RISK, TRAJECTORY, log_models, register_bundle
from prlp.registry.promotion import (
    CHALLENGER,
    CHAMPION,
    METRICS_TAG,
    gate_version,
    version_by_alias,
)
from prlp.registry.register import register_and_gate
from prlp.registry.rules import rules_tags
from prlp.registry.tracking import log_retrain

pytestmark = pytest.mark.slow

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432"
PG = "postgresql+psycopg2://postgres@127.0.0.1:5432"  # mlflow would pick psycopg 3
FAST = MlflowParams(retries=2, backoff_s=0.2, lock_timeout_s=60, lock_ttl_s=60)


def params_for(url: str, retries: int = 2, backoff_s: float = 0.2) -> Params:
    return Params(mlflow=MlflowParams(tracking_uri=url, retries=retries, backoff_s=backoff_s))


@pytest.fixture(scope="module", autouse=True)
def _no_env_uri(monkeypatch_module):
    monkeypatch_module.delenv("MLFLOW_TRACKING_URI", raising=False)


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    """Both servers, started in parallel (start-up dominates): ``{"sqlite": url, "postgres": ...}``.

    PostgreSQL gets a fresh database, dropped afterwards; without PostgreSQL its entry is the
    reason to skip.
    """
    root = tmp_path_factory.mktemp("mlflow")
    t0 = time.monotonic()
    starters = {"sqlite": lambda: start_server(f"sqlite:///{root}/mlflow.db", root)}
    procs = {"sqlite": starters["sqlite"]()}
    admin, db, out = None, None, {}
    try:
        import psycopg2

        admin = psycopg2.connect(f"{PG_ADMIN}/postgres", connect_timeout=3)
        admin.autocommit = True
        db = f"prlp_test_{uuid.uuid4().hex[:10]}"
        with admin.cursor() as cur:
            cur.execute(f'CREATE DATABASE "{db}"')
        (root / "pg").mkdir()
        starters["postgres"] = lambda: start_server(f"{PG}/{db}", root / "pg")
        procs["postgres"] = starters["postgres"]()
    except Exception as exc:  # no driver or no server
        out["postgres"] = f"PostgreSQL not reachable at {PG_ADMIN} ({str(exc).strip()})"
    try:
        for name in list(procs):
            procs[name] = up(starters[name], started=procs[name])
            out[name] = procs[name][1]
        print(f"mlflow servers {sorted(procs)} up in {time.monotonic() - t0:.1f} s")
        yield out
    finally:
        for proc, _ in procs.values():
            stop(proc)
        if admin is not None:
            with admin.cursor() as cur:
                if db:
                    cur.execute(
                        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = %s",
                        (db,),
                    )
                    cur.execute(f'DROP DATABASE IF EXISTS "{db}"')
            admin.close()


@pytest.fixture(scope="module")
def sqlite_server(servers):
    return servers["sqlite"]


@pytest.fixture(scope="module")
def postgres_server(servers):
    if not servers["postgres"].startswith("http"):
        pytest.skip(servers["postgres"])
    return servers["postgres"]


@pytest.fixture(scope="module")
def predictor(tmp_path_factory):
    pred, features = make_predictor()
    directory = pred.save(tmp_path_factory.mktemp("predictor") / "predictor")
    return pred, features, directory


@pytest.fixture(scope="module")
def logged(sqlite_server, predictor, tmp_path_factory):
    """One retrain run on the sqlite server with its three models logged (not registered)."""
    _, features, directory = predictor
    params = params_for(sqlite_server)
    metrics = write_metrics_dir(tmp_path_factory.mktemp("m"), risk_metrics(0.02, 0.1, 0.9))
    run = log_retrain(params, metrics, repo=REPO)
    client = make_client(params.mlflow)
    models = log_models(
        client, run.run_id, ModelParts.from_predictor_dir(directory), FAST, features.head(8)
    )
    return client, run.run_id, models


def fresh(client) -> None:
    """Start a gate test with no champion/challenger (versions stay registered)."""
    for name in (TRAJECTORY, CLASSIFIER, RISK):
        for alias in (CHAMPION, CHALLENGER):
            with contextlib.suppress(Exception):
                client.delete_registered_model_alias(name, alias)


def candidate(logged, dangerous: float, alert: float, accuracy: float) -> str:
    client, run_id, models = logged
    metrics = gate_metrics(dangerous, alert, accuracy)
    tags = {METRICS_TAG: metrics.to_json(), **rules_tags(GATE, ())}
    versions = register_bundle(client, run_id, models, tags, FAST)
    return versions[RISK].version


def champion(client) -> str | None:
    mv = version_by_alias(client, RISK, CHAMPION)
    return mv.version if mv else None


GATE = GateParams()


def test_retrain_run_records_params_metrics_lineage_and_nested_runs(sqlite_server, tmp_path):
    params = params_for(sqlite_server)
    metrics = write_metrics_dir(tmp_path / "metrics", risk_metrics(0.02, 0.1, 0.9))
    plots = tmp_path / "plots"
    (plots / "risk").mkdir(parents=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.plot([0, 1], [1, 0])
    plt.savefig(plots / "risk" / "confusion.png")
    plt.close()
    (tmp_path / "dvc.lock").write_text(
        "schema: '2.0'\nstages:\n  evaluate:\n    cmd: x\n    deps:\n    - path: data/f.parquet\n"
        "      hash: md5\n      md5: d41d8\n"
    )
    from prlp.registry.tracking import collect_lineage

    lineage = collect_lineage(
        REPO, bag_ids=["bag-2", "bag-1"], datasets=["kitti"], dvc_lock=tmp_path / "dvc.lock"
    )
    run = log_retrain(
        params, metrics, plots_dir=plots, data_summary={"tracks": 12}, lineage=lineage
    )
    client = make_client(params.mlflow)
    parent = client.get_run(run.run_id)
    assert parent.info.status == "FINISHED" and parent.info.run_name == "retrain"
    assert parent.data.params["gate.max_dangerous_error"] == "0.05"
    assert parent.data.params["trajectory.t_pred_study"] == "[1, 2, 3, 4, 5, 6, 7, 8]"
    assert parent.data.metrics["kitti.risk.error.dangerous"] == pytest.approx(0.02)
    tags = parent.data.tags
    assert len(tags["mlflow.source.git.commit"]) == 40
    assert tags["prlp.bags"] == "bag-1,bag-2" and tags["prlp.datasets"] == "kitti"  # as given
    assert tags["prlp.dvc.evaluate.dep.data/f.parquet"] == "d41d8" and tags["prlp.audit_id"]
    arts = {a.path for a in client.list_artifacts(run.run_id)}
    assert {"figures", "metrics", "lineage.json", "data_summary.json"} <= arts
    assert [a.path for a in client.list_artifacts(run.run_id, "figures/risk")] == [
        "figures/risk/confusion.png"
    ]
    child = client.get_run(run.children["kitti"])
    assert child.data.tags["mlflow.parentRunId"] == run.run_id
    history = client.get_metric_history(child.info.run_id, "trajectory.ade.lstm")
    assert sorted((m.step, m.value) for m in history)[4] == (5, 0.5)
    assert child.data.metrics["classifier.all.gaussian.accuracy"] == 0.9
    assert child.data.metrics["risk.confusion.dangerous.alert"] == 10.0
    assert child.data.metrics["clustering.silhouette.sc"] == 0.38


SUBPROCESS_LOAD = """
import sys, mlflow, mlflow.pyfunc, pandas as pd
mlflow.set_tracking_uri(sys.argv[1])
features = pd.read_parquet(sys.argv[2])
mlflow.pyfunc.load_model("models:/prlp-risk@champion").predict(features).to_parquet(sys.argv[3])
"""


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_register_gate_and_load_champion_in_a_fresh_process(backend, request, predictor, tmp_path):
    url = request.getfixturevalue(f"{backend}_server")
    pred, features, directory = predictor
    params = params_for(url)
    client = make_client(params.mlflow)
    fresh(client)
    metrics = write_metrics_dir(tmp_path / "metrics", risk_metrics(0.02, 0.1, 0.9))
    run = log_retrain(params, metrics, repo=REPO)
    t0 = time.monotonic()
    decision = register_and_gate(
        run.run_id,
        ModelParts.from_predictor_dir(directory),
        metrics,
        params,
        example=features.head(8),
    )
    print(f"{backend}: register_and_gate {time.monotonic() - t0:.1f} s")
    assert decision.promote, decision.reason
    assert champion(client) == decision.version
    for name in (TRAJECTORY, CLASSIFIER):
        mv = version_by_alias(client, name, CHAMPION)
        assert mv is not None and mv.run_id == run.run_id
    if backend == "sqlite":  # the component models load with their flavors
        import mlflow.artifacts
        import mlflow.pyfunc

        def local(name: str) -> str:  # no global URIs: mlflow.set_tracking_uri sets the env var
            source = version_by_alias(client, name, CHAMPION).source
            dst = str(tmp_path / name)
            return mlflow.artifacts.download_artifacts(source, dst_path=dst, tracking_uri=url)

        traj = mlflow.pyfunc.load_model(local(TRAJECTORY)).predict(features)
        assert list(traj.columns) == ["track_id", "frame", "k", "x", "y"] and len(traj) > 0
        clf = mlflow.pyfunc.load_model(local(CLASSIFIER))
        states = pred.predict(features)[["x", "y", "vx", "vy", "ttc"]]
        served = pred.phi_all.predict(states.to_numpy())  # the served decision, offsets included
        assert (clf.predict(states)["level"].to_numpy() == served).all()
    from prlp.registry.serving import load_risk_model  # what prlp predict uses, over HTTP too

    safe = load_risk_model(f"models:/{RISK}@{CHAMPION}", params.mlflow).predict(features)
    assert list(safe["level"]) == list(pred.predict(features)["level"])
    run_tags = client.get_run(run.run_id).data.tags
    assert run_tags["prlp.gate.decision"] == "promoted"
    summary = client.download_artifacts(
        run.run_id, f"gate/decision-v{decision.version}.md", str(tmp_path)
    )
    assert "promoted" in Path(summary).read_text()

    features.to_parquet(tmp_path / "features.parquet")
    out = tmp_path / "served.parquet"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", SUBPROCESS_LOAD, url, str(tmp_path / "features.parquet"), str(out)],
        capture_output=True,
        text=True,
        env=server_env(),
        cwd=tmp_path,
        timeout=180,
    )
    print(f"{backend}: fresh-process load + predict {time.monotonic() - t0:.1f} s")
    assert proc.returncode == 0, proc.stderr[-3000:]
    expected = pred.predict(features)
    got = pd.read_parquet(out)
    assert list(got.columns) == list(expected.columns) and len(got) == len(expected)
    assert (got["level"].to_numpy() == expected["level"].to_numpy()).all()
    num = [c for c in expected.columns if expected[c].dtype.kind == "f"]
    np.testing.assert_allclose(got[num].to_numpy(), expected[num].to_numpy(), rtol=1e-6, atol=1e-9)


def test_dangerous_miss_rate_above_threshold_is_rejected_and_champion_kept(logged):
    client = logged[0]
    fresh(client)
    good = candidate(logged, 0.02, 0.10, 0.90)
    assert gate_version(client, good, GATE, FAST).promote
    bad = candidate(logged, 0.08, 0.05, 0.99)
    decision = gate_version(client, bad, GATE, FAST)
    assert not decision.promote and "Dangerous miss rate" in decision.reason
    assert champion(client) == good
    assert version_by_alias(client, RISK, CHALLENGER).version == bad
    tags = client.get_model_version(RISK, bad).tags
    assert tags["prlp.gate.decision"] == "rejected" and tags["prlp.gate.champion_before"] == good
    assert json.loads(tags["prlp.gate.numbers"])["candidate"]["datasets"]["kitti"][
        "dangerous_error"
    ] == pytest.approx(0.08)


def test_candidate_beating_champion_is_promoted_and_tie_follows_rule(logged):
    client = logged[0]
    fresh(client)
    first = candidate(logged, 0.03, 0.12, 0.90)
    assert gate_version(client, first, GATE, FAST).promote
    better = candidate(logged, 0.01, 0.08, 0.93)
    assert gate_version(client, better, GATE, FAST).promote
    assert champion(client) == better
    tie = candidate(logged, 0.01 + GATE.error_tolerance, 0.08, 0.93 - GATE.max_accuracy_drop)
    decision = gate_version(client, tie, GATE, FAST)
    assert decision.promote and "ties go to the candidate" in decision.reason
    assert champion(client) == tie and version_by_alias(client, RISK, CHALLENGER) is None
    worse = candidate(logged, 0.02 + GATE.error_tolerance, 0.08, 0.93)
    assert not gate_version(client, worse, GATE, FAST).promote
    assert champion(client) == tie


def test_a_bundle_without_a_trajectory_model_leaves_no_stale_trajectory_alias(logged):
    """A bundle serving constant velocity has no prlp-trajectory: promoting it must not leave
    prlp-trajectory@champion on an older bundle's LSTM (served by alias, it would be stale)."""
    client, run_id, models = logged
    fresh(client)
    first = candidate(logged, 0.03, 0.12, 0.90)
    assert gate_version(client, first, GATE, FAST).promote
    assert version_by_alias(client, TRAJECTORY, CHAMPION) is not None
    without = {name: model for name, model in models.items() if name != TRAJECTORY}
    tags = {METRICS_TAG: gate_metrics(0.01, 0.08, 0.93).to_json(), **rules_tags(GATE, ())}
    versions = register_bundle(client, run_id, without, tags, FAST)
    assert TRAJECTORY not in versions
    assert gate_version(client, versions[RISK].version, GATE, FAST).promote
    assert champion(client) == versions[RISK].version
    assert version_by_alias(client, TRAJECTORY, CHAMPION) is None
    assert version_by_alias(client, TRAJECTORY, CHALLENGER) is None
    classifier = version_by_alias(client, CLASSIFIER, CHAMPION)
    assert classifier is not None and classifier.version == versions[CLASSIFIER].version


def test_concurrent_promotions_leave_exactly_one_champion_the_better_one(logged, sqlite_server):
    """Two gates race (separate clients, a widened critical section): no lost update."""
    client = logged[0]
    fresh(client)
    base = candidate(logged, 0.03, 0.12, 0.90)
    assert gate_version(client, base, GATE, FAST).promote
    good = candidate(logged, 0.02, 0.10, 0.91)
    best = candidate(logged, 0.005, 0.05, 0.95)
    inside: list[str] = []
    overlaps: list[str] = []
    results: dict[str, object] = {}
    busy = threading.Lock()

    def gate(version: str) -> None:
        def hook() -> None:
            inside.append(version)
            if not busy.acquire(blocking=False):
                overlaps.append(version)
                return
            time.sleep(0.8)  # widen the read-decide-write window
            busy.release()

        results[version] = gate_version(
            make_client(params_for(sqlite_server).mlflow), version, GATE, FAST, critical_hook=hook
        )

    threads = [threading.Thread(target=gate, args=(v,)) for v in (good, best)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert set(results) == {good, best}, results
    assert not overlaps, "two gates were inside the critical section at once"
    assert champion(client) == best  # either order ends with the better model
    seqs = sorted(
        int(client.get_model_version(RISK, v).tags["prlp.gate.sequence"]) for v in (good, best)
    )
    assert seqs[1] == seqs[0] + 1
    second = inside[1]
    assert results[second].champion_version == (inside[0] if results[inside[0]].promote else base)
    from mlflow.exceptions import MlflowException

    with pytest.raises(MlflowException):
        client.get_registered_model("prlp-gate-lock")  # released


def test_a_gate_that_overran_its_lease_and_was_taken_over_writes_nothing(logged, sqlite_server):
    """The lease is renewed before each group of writes: a holder taken over stops there."""
    from prlp.registry.lock import GateLockLostError, RegistryLock

    client = logged[0]
    fresh(client)
    base = candidate(logged, 0.03, 0.12, 0.90)
    assert gate_version(client, base, GATE, FAST).promote
    better = candidate(logged, 0.01, 0.05, 0.95)
    short = FAST.model_copy(update={"lock_ttl_s": 0.5, "lock_timeout_s": 5.0})
    other = RegistryLock(make_client(params_for(sqlite_server).mlflow), short)

    def overrun() -> None:
        time.sleep(0.8)  # past the lease: the other gate takes the lock over as stale
        other.acquire()

    try:
        with pytest.raises(GateLockLostError, match="taken over"):
            gate_version(client, better, GATE, short, critical_hook=overrun)
    finally:
        other.release()
    assert champion(client) == base
    tags = client.get_model_version(RISK, better).tags
    assert "prlp.gate.decision" not in tags and version_by_alias(client, RISK, CHALLENGER) is None


def test_two_processes_promoting_at_once_leave_one_champion(logged, sqlite_server, tmp_path):
    client = logged[0]
    fresh(client)
    a = candidate(logged, 0.02, 0.10, 0.91)
    b = candidate(logged, 0.01, 0.09, 0.92)
    env = {**server_env(), "MLFLOW_TRACKING_URI": sqlite_server}
    params_file = tmp_path / "params.yaml"
    params_file.write_text("mlflow:\n  retries: 2\n  backoff_s: 0.2\n")
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "prlp.cli",
                "registry",
                "promote",
                "--version",
                v,
                "--params",
                str(params_file),
            ],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for v in (a, b)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode in (0, 3) for p in procs), outs
    assert champion(client) == b
    tags = [client.get_model_version(RISK, v).tags for v in (a, b)]
    assert (
        sorted(int(t["prlp.gate.sequence"]) for t in tags)[1]
        - sorted(int(t["prlp.gate.sequence"]) for t in tags)[0]
        == 1
    )


def test_cli_log_then_show(logged, sqlite_server, tmp_path):
    env = {**server_env(), "MLFLOW_TRACKING_URI": sqlite_server, "COLUMNS": "200"}
    params = tmp_path / "params.yaml"
    params.write_text("mlflow:\n  retries: 1\n")
    metrics = write_metrics_dir(tmp_path / "metrics", risk_metrics(0.02, 0.1, 0.9))

    def prlp(*args: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-m", "prlp.cli", "registry", *args, "--params", str(params)]
        return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)

    logged_run = prlp("log", "--metrics-dir", str(metrics), "--bag", "b-7")
    assert logged_run.returncode == 0, logged_run.stderr
    run_id = re.search(r"^run ([0-9a-f]{32})", logged_run.stdout, re.M).group(1)
    assert (
        make_client(params_for(sqlite_server).mlflow).get_run(run_id).data.tags["prlp.bags"]
        == "b-7"
    )
    bad = candidate(logged, 0.08, 0.05, 0.99)
    gated = prlp("promote", "--version", bad)
    assert gated.returncode == 3 and f"prlp-risk version {bad}: rejected" in gated.stdout
    shown = prlp("show")
    assert shown.returncode == 0, shown.stderr
    assert "champion" in shown.stdout and "prlp-risk" in shown.stdout
    assert "rejected" in shown.stdout
    missing = prlp("promote", "--run-id", run_id)
    assert missing.returncode == 1 and "has no registered prlp-risk version" in missing.stderr


def test_mlflow_models_serve_answers_invocations(logged, sqlite_server, predictor, tmp_path):
    pred, features, _ = predictor
    client = logged[0]
    if champion(client) is None:
        assert gate_version(client, candidate(logged, 0.01, 0.05, 0.95), GATE, FAST).promote
    env = {**server_env(), "MLFLOW_TRACKING_URI": sqlite_server}
    log = tmp_path / "serve.log"

    def serve() -> tuple[subprocess.Popen, str]:
        port = free_port()
        with log.open("ab") as out:
            proc = subprocess.Popen(
                [str(Path(sys.executable).parent / "mlflow"), "models", "serve",
                 "-m", f"models:/{RISK}@{CHAMPION}", "--env-manager", "local",
                 "-p", str(port), "-h", "127.0.0.1", "-w", "1"],
                cwd=tmp_path, env=env, stdout=out, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        return proc, f"http://127.0.0.1:{port}"

    t0 = time.monotonic()
    try:
        proc, url = up(serve, "/ping", timeout=120)
    except (RuntimeError, TimeoutError) as exc:
        raise AssertionError(log.read_text()[-3000:]) from exc
    try:
        print(f"mlflow models serve up in {time.monotonic() - t0:.1f} s")
        track = features[features["track_id"] == features["track_id"].iloc[0]]
        body = json.dumps(
            {"dataframe_split": json.loads(track.to_json(orient="split", index=False))}
        )
        req = urllib.request.Request(
            f"{url}/invocations",
            data=body.encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=60) as resp:
            answer = json.loads(resp.read())
    finally:
        stop(proc)
    rows = pd.DataFrame(answer["predictions"])
    expected = pred.predict(track)
    assert len(rows) == len(expected) and set(rows["k"]) == {1, 2, 3}
    assert list(rows["level"]) == list(expected["level"])
    np.testing.assert_allclose(rows["p_dangerous"], expected["p_dangerous"], atol=1e-9)


def test_unreachable_server_retries_with_backoff_then_one_clear_error(tmp_path):
    dead = f"http://127.0.0.1:{free_port()}"
    params = params_for(dead, retries=2, backoff_s=0.3)
    metrics = write_metrics_dir(tmp_path / "m", risk_metrics(0.02, 0.1, 0.9))
    with pytest.raises(RegistryUnavailableError, match=rf"{dead} unreachable.*after 3 attempt"):
        log_retrain(params, metrics, repo=REPO)  # the back-off itself: test_registry_gate.py
    with pytest.raises(RegistryUnavailableError):
        register_and_gate("0" * 32, ModelParts(tmp_path), metrics, params)


def test_failed_registration_leaves_no_half_registered_bundle(logged, monkeypatch):
    client, run_id, models = logged
    fresh(client)
    before = {
        n: {mv.version for mv in client.search_model_versions(f"name='{n}'")}
        for n in (TRAJECTORY, CLASSIFIER, RISK)
    }
    real = client.create_model_version

    def flaky(name, *args, **kwargs):
        if name == RISK:
            raise ConnectionError("server went away")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(client, "create_model_version", flaky)
    with pytest.raises(PRLPError, match="unreachable"):
        register_bundle(client, run_id, models, {}, FAST)
    monkeypatch.undo()
    after = {
        n: {mv.version for mv in client.search_model_versions(f"name='{n}'")}
        for n in (TRAJECTORY, CLASSIFIER, RISK)
    }
    assert after == before
    assert champion(client) is None
