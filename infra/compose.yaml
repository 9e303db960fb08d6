# PRLP team stack: PostgreSQL (MLflow + Prefect databases), MinIO (MLflow artifacts + DVC remote),
# MLflow tracking server with basic auth proxying artifacts, Prefect server, a Prefect worker that
# runs this repository's flows from its image, and an optional Dask cluster (profile "dask").
#
#   cp infra/.env.example infra/.env   # then set every secret in it
#   docker compose -f infra/compose.yaml --env-file infra/.env up -d --build
#
# Every published port is bound to 127.0.0.1: reach the stack from another machine through an SSH
# tunnel or a reverse proxy with TLS, or override the bindings in a compose.override.yaml.
# See infra/README.md for the topology, pointing prlp at the stack, backups and upgrades.

x-prlp-image: &prlp-image
  image: ${PRLP_IMAGE:-prlp:latest}
  build:
    context: ..
    dockerfile: infra/Dockerfile

x-prlp-env: &prlp-env
  PREFECT_API_URL: http://prefect-server:4200/api
  MLFLOW_TRACKING_URI: http://mlflow:5000
  MLFLOW_TRACKING_USERNAME: ${MLFLOW_ADMIN_USER:-admin}
  MLFLOW_TRACKING_PASSWORD: ${MLFLOW_ADMIN_PASSWORD:?set MLFLOW_ADMIN_PASSWORD in infra/.env}
  MLFLOW_DISABLE_TELEMETRY: "true"
  AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-prlp}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in infra/.env}
  AWS_ENDPOINT_URL: http://minio:9000
  DVC_NO_ANALYTICS: "1"
  DO_NOT_TRACK: "1"
  PRLP_HOME: /srv/prlp/.prlp
  PRLP_PROJECT_DIR: /srv/prlp
  PRLP_TASK_RUNNER: ${PRLP_TASK_RUNNER:-threads}
  PRLP_DASK_ADDRESS: ${PRLP_DASK_ADDRESS:-}

services:
  postgres:
    image: postgres:16.6-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_USER: prlp
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in infra/.env}
      POSTGRES_DB: prlp
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./postgres/init.sql:/docker-entrypoint-initdb.d/10-databases.sql:ro
    ports:
      - "127.0.0.1:5433:5432"
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U prlp -d prlp"]
      interval: 5s
      timeout: 3s
      retries: 20

  minio:
    image: minio/minio:RELEASE.2025-04-22T22-12-26Z
    restart: unless-stopped
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-prlp}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in infra/.env}
    volumes:
      - miniodata:/data
    ports:
      - "127.0.0.1:9000:9000"
      - "127.0.0.1:9001:9001"
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 3s
      retries: 20

  minio-buckets:
    image: minio/mc:RELEASE.2025-04-16T18-13-26Z
    depends_on:
      minio:
        condition: service_healthy
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-prlp}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in infra/.env}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        mc alias set local http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD" &&
        mc mb --ignore-existing local/mlflow local/dvc &&
        mc version enable local/dvc
    restart: "no"

  mlflow:
    <<: *prlp-image
    restart: unless-stopped
    depends_on:
      postgres:
        condition: service_healthy
      minio-buckets:
        condition: service_completed_successfully
    environment:
      PGPASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in infra/.env}
      MLFLOW_AUTH_CONFIG_PATH: /tmp/basic_auth.ini
      MLFLOW_AUTH_ADMIN_USERNAME: ${MLFLOW_ADMIN_USER:-admin}
      MLFLOW_AUTH_ADMIN_PASSWORD: ${MLFLOW_ADMIN_PASSWORD:?set MLFLOW_ADMIN_PASSWORD in infra/.env}
      MLFLOW_FLASK_SERVER_SECRET_KEY: ${MLFLOW_SECRET_KEY:?set MLFLOW_SECRET_KEY in infra/.env}
      MLFLOW_SERVER_ENABLE_JOB_EXECUTION: "false"
      MLFLOW_DISABLE_TELEMETRY: "true"
      AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-prlp}
      AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in infra/.env}
      MLFLOW_S3_ENDPOINT_URL: http://minio:9000
    entrypoint: ["/bin/sh", "/opt/prlp/infra/mlflow/start.sh"]
    ports:
      - "127.0.0.1:5000:5000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:5000/health')"]
      interval: 10s
      timeout: 5s
      retries: 30

  prefect-server:
    image: prefecthq/prefect:3.9.4-python3.11
    restart: unless-stopped
    depends_on:
      postgres:
        condition: service_healthy
    command: ["prefect", "server", "start", "--host", "0.0.0.0", "--port", "4200"]
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://prlp:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in infra/.env}@postgres:5432/prefect
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
      PREFECT_UI_API_URL: ${PREFECT_UI_API_URL:-http://127.0.0.1:4200/api}
    ports:
      - "127.0.0.1:4200:4200"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:4200/api/health')"]
      interval: 10s
      timeout: 5s
      retries: 30

  prefect-worker:
    <<: *prlp-image
    restart: unless-stopped
    depends_on:
      prefect-server:
        condition: service_healthy
      mlflow:
        condition: service_healthy
    environment:
      <<: *prlp-env
    working_dir: /srv/prlp
    command: ["/bin/sh", "/opt/prlp/infra/scripts/worker.sh"]
    volumes:
      - project:/srv/prlp

  dask-scheduler:
    <<: *prlp-image
    profiles: ["dask"]
    restart: unless-stopped
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    ports:
      - "127.0.0.1:8787:8787"

  dask-worker:
    <<: *prlp-image
    profiles: ["dask"]
    restart: unless-stopped
    depends_on:
      - dask-scheduler
    environment:
      <<: *prlp-env
    working_dir: /srv/prlp
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "2", "--nthreads", "1"]
    volumes:
      - project:/srv/prlp

volumes:
  pgdata:
  miniodata:
  project:
