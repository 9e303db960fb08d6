#!/bin/sh
# MLflow tracking server with basic auth, PostgreSQL backend, artifacts proxied to S3 (MinIO).
# Secrets stay in the environment: the auth config is written here, at start.
#   PGPASSWORD (required), PGHOST (postgres), PGUSER (prlp), MLFLOW_ARTIFACTS (s3://mlflow)
set -eu
: "${PGPASSWORD:?PGPASSWORD is required}"
db="postgresql+psycopg2://${PGUSER:-prlp}:${PGPASSWORD}@${PGHOST:-postgres}:${PGPORT:-5432}"
cat > "${MLFLOW_AUTH_CONFIG_PATH:=/tmp/basic_auth.ini}" <<INI
[mlflow]
default_permission = READ
database_uri = ${db}/mlflow_auth
authorization_function = mlflow.server.auth:authenticate_request_basic_auth
INI
export MLFLOW_AUTH_CONFIG_PATH
exec mlflow server \
  --app-name basic-auth \
  --backend-store-uri "${db}/mlflow" \
  --artifacts-destination "${MLFLOW_ARTIFACTS:-s3://mlflow}" \
  --serve-artifacts \
  --host 0.0.0.0 --port 5000 --workers "${MLFLOW_WORKERS:-2}"
