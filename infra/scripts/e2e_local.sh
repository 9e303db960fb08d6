#!/usr/bin/env bash
# End to end without Docker: the flows, unchanged, against an MLflow tracking server (PostgreSQL
# backend, basic auth, proxied artifacts) and a Prefect server (PostgreSQL) on this machine.
#
#   infra/scripts/e2e_local.sh [PROJECT_DIR]
#
# PROJECT_DIR: a prlp project (dvc.yaml, params.yaml, git + DVC). Default: a throw-away project
# of the real pipeline on a small KITTI slice of the public data (tests/dvc_harness.py) with one
# synthetic bag in its landing zone. Needs PostgreSQL on 127.0.0.1:5432 (user postgres, trust
# auth; PRLP_E2E_PGUSER overrides the user). Fresh databases are created and dropped at the end.
# Prints the nightly flow's summary, then checks the Prefect run and the registered model.
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
BIN=${PRLP_BIN:-$REPO/.venv/bin}
PY=$BIN/python
PGUSER=${PRLP_E2E_PGUSER:-postgres}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/prlp-e2e.XXXXXX")
SUFFIX=$(date +%s)_$$
DBS=("prlp_e2e_mlflow_$SUFFIX" "prlp_e2e_auth_$SUFFIX" "prlp_e2e_prefect_$SUFFIX")
PIDS=()

log() { printf '[e2e] %s\n' "$*" >&2; }
psql_admin() { psql -h 127.0.0.1 -p 5432 -U "$PGUSER" -d postgres -v ON_ERROR_STOP=1 -qAt -c "$1"; }
free_port() { "$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
wait_up() {  # url seconds name
  local deadline=$((SECONDS + $2))
  until curl -fs -o /dev/null "$1" 2>/dev/null; do
    ((SECONDS < deadline)) || { log "$3 not up after $2 s"; tail -n 40 "$WORK/$3.log" >&2; return 1; }
    sleep 1
  done
  log "$3 up: $1"
}
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  for db in "${DBS[@]}"; do psql_admin "DROP DATABASE IF EXISTS $db WITH (FORCE)" || true; done
  [[ -n "${PRLP_E2E_KEEP:-}" ]] || rm -rf "$WORK"
}
trap cleanup EXIT

pg_isready -h 127.0.0.1 -p 5432 -q || { log "PostgreSQL not reachable on 127.0.0.1:5432"; exit 77; }
for db in "${DBS[@]}"; do psql_admin "CREATE DATABASE $db"; done
PG="postgresql+psycopg2://$PGUSER@127.0.0.1:5432"

# MLflow: basic auth (users in PostgreSQL), runs in PostgreSQL, artifacts proxied by the server.
MPORT=$(free_port)
cat > "$WORK/basic_auth.ini" <<INI
[mlflow]
default_permission = READ
database_uri = $PG/${DBS[1]}
authorization_function = mlflow.server.auth:authenticate_request_basic_auth
INI
MLFLOW_AUTH_CONFIG_PATH=$WORK/basic_auth.ini MLFLOW_AUTH_ADMIN_USERNAME=admin \
  MLFLOW_AUTH_ADMIN_PASSWORD=e2e-admin-pass MLFLOW_FLASK_SERVER_SECRET_KEY=e2e-secret \
  MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false MLFLOW_DISABLE_TELEMETRY=true \
  "$BIN/mlflow" server --app-name basic-auth --backend-store-uri "$PG/${DBS[0]}" \
  --artifacts-destination "$WORK/artifacts" --serve-artifacts \
  --host 127.0.0.1 --port "$MPORT" --workers 1 > "$WORK/mlflow.log" 2>&1 &
PIDS+=($!)

# Prefect server on PostgreSQL.
PPORT=$(free_port)
PREFECT_HOME=$WORK/prefect-server PREFECT_SERVER_ANALYTICS_ENABLED=false PREFECT_UI_ENABLED=false \
  PREFECT_API_DATABASE_CONNECTION_URL="postgresql+asyncpg://$PGUSER@127.0.0.1:5432/${DBS[2]}" \
  "$BIN/prefect" server start --host 127.0.0.1 --port "$PPORT" > "$WORK/prefect.log" 2>&1 &
PIDS+=($!)

PROJECT=${1:-}
if [[ -z "$PROJECT" ]]; then
  PROJECT=$WORK/project
  log "making a throw-away project in $PROJECT"
  PYTHONPATH=$REPO/tests "$PY" - "$PROJECT" "$WORK/shared" <<'PY'
import sys
from pathlib import Path

from dvc_harness import FAST, make_shared_slice, new_project
from prlp.paths import shared_data_dir
from prlp.sim.drive import DriveOptions, write_drive
from prlp.sim.lidar import LidarModel

project, shared = Path(sys.argv[1]), Path(sys.argv[2])
new_project(project, make_shared_slice(shared_data_dir(), shared), {**FAST, "datasets": ["kitti"]})
(project / "data" / "sensors.yaml").unlink(missing_ok=True)  # placeholder: autodetect bag topics
opts = DriveOptions(camera_hz=0, image="none", detections=False, lidar=LidarModel(azimuth_steps=900))
write_drive(project / "data" / "landing" / "drive.bag", "crossing", "ros1", seed=7, duration_s=1.0, options=opts)
PY
  export PRLP_SHARED_DATA=$WORK/shared DVC_SITE_CACHE_DIR=$WORK/dvc-site
fi

wait_up "http://127.0.0.1:$MPORT/health" 180 mlflow
wait_up "http://127.0.0.1:$PPORT/api/health" 180 prefect

export PREFECT_API_URL=http://127.0.0.1:$PPORT/api
export MLFLOW_TRACKING_URI=http://127.0.0.1:$MPORT
export MLFLOW_TRACKING_USERNAME=admin MLFLOW_TRACKING_PASSWORD=e2e-admin-pass
export PREFECT_SERVER_ANALYTICS_ENABLED=false MLFLOW_DISABLE_TELEMETRY=true DVC_NO_ANALYTICS=1
export PRLP_HOME=$PROJECT/.prlp

log "prlp flow nightly --project $PROJECT"
# exit 3: the gate rejected the candidate, 4: a bag was quarantined; both are a night that ran
rc=0
"$BIN/prlp" flow nightly --project "$PROJECT" || rc=$?
log "prlp flow nightly exited $rc"
[ "$rc" -eq 0 ] || [ "$rc" -eq 3 ] || [ "$rc" -eq 4 ] || { log "nightly failed (exit $rc)"; exit "$rc"; }

"$PY" - <<'PY'
import os

import httpx
from mlflow import MlflowClient

api = os.environ["PREFECT_API_URL"]
runs = httpx.post(f"{api}/flow_runs/filter", json={"limit": 20}, timeout=10).json()
states = {r["name"]: (r["state_type"], r["flow_id"]) for r in runs}
flows = {f["id"]: f["name"] for f in httpx.post(f"{api}/flows/filter", json={}, timeout=10).json()}
done = {flows[fid] for st, fid in states.values() if st == "COMPLETED"}
assert {"prlp-nightly", "prlp-ingest", "prlp-retrain"} <= done, done
client = MlflowClient()
versions = client.search_model_versions("name='prlp-risk'")
assert versions, "no prlp-risk version registered"
v = max(versions, key=lambda m: int(m.version))
print(f"[e2e] OK: Prefect runs {sorted(done)} completed on PostgreSQL; "
      f"prlp-risk v{v.version} ({v.tags.get('prlp.gate.decision')}) in MLflow on PostgreSQL")
PY
