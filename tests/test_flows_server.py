"""Integration: a real ``prefect server`` on the machine's PostgreSQL, deployments, a worker.

`prlp deploy apply` creates the process work pool, the retrain concurrency limit and the three
deployments (nightly with its cron schedule); a run of ``prlp-ingest`` is triggered through the
API and executed by ``prefect worker start --run-once``. Skipped with a reason when PostgreSQL
(127.0.0.1:5432, user postgres) or asyncpg is unavailable.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_registry_support import free_port, stop, up

from prlp.paths import REPO_ROOT

pytestmark = [pytest.mark.slow, pytest.mark.postgres]
BIN = Path(sys.executable).parent
PG = "postgres@127.0.0.1:5432"


@pytest.fixture(scope="module")
def postgres_db() -> Iterator[str]:
    """A fresh database on the local PostgreSQL, dropped afterwards."""
    pytest.importorskip("asyncpg", reason="asyncpg is needed for Prefect on PostgreSQL")
    psycopg2 = pytest.importorskip("psycopg2")
    try:
        conn = psycopg2.connect(host="127.0.0.1", port=5432, user="postgres", connect_timeout=3)
    except psycopg2.OperationalError as exc:
        pytest.skip(f"PostgreSQL unreachable at {PG}: {exc}".splitlines()[0])
    conn.autocommit = True
    name = f"prlp_test_{uuid.uuid4().hex[:10]}"
    with conn.cursor() as cur:
        cur.execute(f"CREATE DATABASE {name}")
    try:
        yield name
    finally:
        with conn.cursor() as cur:
            cur.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        conn.close()


@pytest.fixture(scope="module")
def prefect_server(postgres_db: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """``prefect server start`` on PostgreSQL; yields the environment that points at it."""
    home = tmp_path_factory.mktemp("prefect-server-home")
    env = {
        **os.environ,
        "PREFECT_HOME": str(home),
        "PREFECT_API_DATABASE_CONNECTION_URL": f"postgresql+asyncpg://{PG}/{postgres_db}",
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_UI_ENABLED": "false",
        "DO_NOT_TRACK": "1",
    }
    env.pop("PREFECT_API_URL", None)
    log = home / "server.log"

    def start() -> tuple[subprocess.Popen, str]:
        port = free_port()
        with log.open("a") as out:
            proc = subprocess.Popen(
                [str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1",
                 "--port", str(port)],
                env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
            )  # fmt: skip
        return proc, f"http://127.0.0.1:{port}/api"

    try:
        proc, api = up(start, "/health", timeout=120)
    except (RuntimeError, TimeoutError) as exc:
        raise RuntimeError(f"prefect server did not start: {log.read_text()[-2000:]}") from exc
    try:
        client_env = {k: v for k, v in env.items() if k != "PREFECT_API_DATABASE_CONNECTION_URL"}
        client_env["PREFECT_API_URL"] = api
        yield {"api": api, "env": client_env, "db": postgres_db}
    finally:
        stop(proc)


def test_deployment_with_cron_runs_through_a_worker_on_postgres(prefect_server, tmp_path):
    import httpx

    from prlp.sim.drive import DriveOptions, write_drive
    from prlp.sim.lidar import LidarModel

    api, env = prefect_server["api"], prefect_server["env"]
    project = tmp_path / "project"
    (project / "data" / "landing").mkdir(parents=True)
    opts = DriveOptions(
        camera_hz=0, image="none", detections=False, lidar=LidarModel(azimuth_steps=900)
    )
    bag = write_drive(
        tmp_path / "drive.bag", "crossing", "ros1", seed=5, duration_s=1.0, options=opts
    )
    shutil.copy2(bag, project / "data" / "landing" / "drive.bag")

    applied = subprocess.run(
        [str(BIN / "prlp"), "deploy", "apply", "--project", str(project)],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert applied.returncode == 0, applied.stderr[-2000:]
    assert "deployment prlp-nightly" in applied.stdout and "0 2 * * *" in applied.stdout

    http = httpx.Client(base_url=api, timeout=10)
    nightly = http.get("/deployments/name/prlp-nightly/prlp-nightly").json()
    assert [s["schedule"]["cron"] for s in nightly["schedules"]] == ["0 2 * * *"]
    assert nightly["work_pool_name"] == "prlp-process"
    assert nightly["global_concurrency_limit"]["limit"] == 1
    assert http.get("/v2/concurrency_limits/prlp-retrain").json()["limit"] == 1
    ingest_dep = http.get("/deployments/name/prlp-ingest/prlp-ingest").json()
    run = http.post(f"/deployments/{ingest_dep['id']}/create_flow_run", json={}).json()

    worker = subprocess.run(
        [str(BIN / "prefect"), "worker", "start", "--pool", "prlp-process", "--run-once"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=REPO_ROOT,
    )
    deadline = time.monotonic() + 60
    state = http.get(f"/flow_runs/{run['id']}").json()["state"]
    while state["type"] not in ("COMPLETED", "FAILED", "CRASHED") and time.monotonic() < deadline:
        time.sleep(1)
        state = http.get(f"/flow_runs/{run['id']}").json()["state"]
    assert state["type"] == "COMPLETED", (state, worker.stdout[-3000:], worker.stderr[-3000:])
    assert (project / "data" / "raw" / "drive.bag").exists()
    assert (project / "data" / "interim" / "manifest.parquet").exists()  # + tracks/ partitions


def test_deploy_serve_creates_the_scheduled_nightly_deployment(prefect_server, tmp_path):
    import httpx

    env = prefect_server["env"]
    serve = subprocess.Popen(
        [str(BIN / "prlp"), "deploy", "serve", "--project", str(tmp_path), "--name", "served"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        http = httpx.Client(base_url=prefect_server["api"], timeout=10)
        deadline = time.monotonic() + 120
        response = http.get("/deployments/name/prlp-nightly/served")
        while response.status_code == 404 and time.monotonic() < deadline:
            assert serve.poll() is None, serve.stdout.read() if serve.stdout else ""
            time.sleep(1)
            response = http.get("/deployments/name/prlp-nightly/served")
        deployment = response.json()
        assert [s["schedule"]["cron"] for s in deployment["schedules"]] == ["0 2 * * *"]
        assert deployment["parameters"]["project_dir"] == str(tmp_path.resolve())
        assert deployment["global_concurrency_limit"]["limit"] == 1
    finally:
        serve.terminate()
        serve.wait(30)


def test_prefect_yaml_deploys_with_the_prefect_cli(prefect_server, tmp_path):
    import httpx

    env = {**prefect_server["env"], "PRLP_PROJECT_DIR": str(tmp_path)}
    proc = subprocess.run(
        [str(BIN / "prefect"), "--no-prompt", "deploy", "--all"],
        env=env,
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    http = httpx.Client(base_url=prefect_server["api"], timeout=10)
    nightly = http.get("/deployments/name/prlp-nightly/prlp-nightly").json()
    assert [s["schedule"]["cron"] for s in nightly["schedules"]] == ["0 2 * * *"]
    assert nightly["pull_steps"][0]["prefect.deployments.steps.set_working_directory"]
