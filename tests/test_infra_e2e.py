"""Issue 10: the flows run unchanged against MLflow and Prefect servers on PostgreSQL (no Docker).

Runs ``infra/scripts/e2e_local.sh``: fresh databases, ``mlflow server --app-name basic-auth`` on
PostgreSQL, ``prefect server start`` on PostgreSQL, ``prlp flow nightly`` on a small KITTI slice
plus one synthetic bag, then checks the Prefect runs and the registered model.
"""

from __future__ import annotations

import shutil
import subprocess

import pytest
from process_group import run_group

from prlp.paths import REPO_ROOT

pytestmark = [pytest.mark.slow, pytest.mark.postgres]
SCRIPT = REPO_ROOT / "infra" / "scripts" / "e2e_local.sh"


def test_nightly_flow_against_mlflow_and_prefect_servers_on_postgres(shared_data):
    for tool in ("psql", "pg_isready", "curl"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed")
    if subprocess.run(
        ["pg_isready", "-h", "127.0.0.1", "-p", "5432", "-q"], check=False
    ).returncode:
        pytest.skip("PostgreSQL not reachable on 127.0.0.1:5432")
    proc = run_group(["bash", str(SCRIPT)], timeout=1500)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "[e2e] OK" in proc.stdout
    assert "retrain: prlp-risk v1" in proc.stdout
