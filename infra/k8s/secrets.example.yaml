# Template of the `prlp-secrets` Secret (never commit real values; prefer a secret manager, or
# `kubectl create secret generic prlp-secrets --from-env-file=infra/.env`).
apiVersion: v1
kind: Secret
metadata:
  name: prlp-secrets
type: Opaque
stringData:
  PGPASSWORD: change-me-postgres
  MLFLOW_AUTH_ADMIN_USERNAME: admin
  MLFLOW_AUTH_ADMIN_PASSWORD: change-me-mlflow
  MLFLOW_FLASK_SERVER_SECRET_KEY: change-me-long-random-string
  MLFLOW_TRACKING_USERNAME: admin
  MLFLOW_TRACKING_PASSWORD: change-me-mlflow
  AWS_ACCESS_KEY_ID: prlp
  AWS_SECRET_ACCESS_KEY: change-me-minio
---
apiVersion: v1
kind: Secret
metadata:
  name: prefect-db
type: Opaque
stringData:
  connection-string: postgresql+asyncpg://prlp:change-me-postgres@postgres.prlp.svc.cluster.local:5432/prefect
