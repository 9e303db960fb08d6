#!/bin/sh
# MLflow tracking server with basic auth, PostgreSQL backend, artifacts proxied to MinIO (s3://mlflow).
# The auth config is written at start so that the database password stays in the environment.
set -eu
cat > "$MLFLOW_AUTH_CONFIG_PATH" <<INI
[mlflow]
default_permission = READ
database_uri = postgresql://prlp:${PGPASSWORD}@postgres:5432/mlflow_auth
authorization_function = mlflow.server.auth:authenticate_request_basic_auth
INI
exec mlflow server \
  --app-name basic-auth \
  --backend-store-uri "postgresql://prlp:${PGPASSWORD}@postgres:5432/mlflow" \
  --artifacts-destination s3://mlflow \
  --serve-artifacts \
  --host 0.0.0.0 --port 5000 --workers 2
