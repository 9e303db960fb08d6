# MLflow tracking server for PRLP on Kubernetes: PostgreSQL backend, basic auth, artifacts proxied
# to S3 (MinIO or a cloud bucket). Secrets come from `prlp-secrets` (README step 2).
#   kubectl apply -n prlp -f infra/k8s/mlflow.yaml
apiVersion: v1
kind: ConfigMap
metadata:
  name: prlp-config
data:
  MLFLOW_TRACKING_URI: http://mlflow.prlp.svc.cluster.local:5000
  PREFECT_API_URL: http://prefect-server.prlp.svc.cluster.local:4200/api
  AWS_ENDPOINT_URL: http://minio.prlp.svc.cluster.local:9000
  MLFLOW_S3_ENDPOINT_URL: http://minio.prlp.svc.cluster.local:9000
  MLFLOW_DISABLE_TELEMETRY: "true"
  DVC_NO_ANALYTICS: "1"
  PRLP_TASK_RUNNER: threads
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlflow
  labels: {app: mlflow}
spec:
  replicas: 1
  selector:
    matchLabels: {app: mlflow}
  template:
    metadata:
      labels: {app: mlflow}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: mlflow
          image: registry.example.org/prlp:0.1.0
          command: ["/bin/sh", "/opt/prlp/infra/mlflow/start.sh"]
          envFrom:
            - secretRef: {name: prlp-secrets}
            - configMapRef: {name: prlp-config}
          env:
            - {name: MLFLOW_AUTH_CONFIG_PATH, value: /tmp/basic_auth.ini}
            - {name: PGHOST, value: postgres.prlp.svc.cluster.local}
            - {name: MLFLOW_SERVER_ENABLE_JOB_EXECUTION, value: "false"}
          ports:
            - {containerPort: 5000, name: http}
          readinessProbe:
            httpGet: {path: /health, port: http}
            initialDelaySeconds: 10
            periodSeconds: 10
          livenessProbe:
            httpGet: {path: /health, port: http}
            initialDelaySeconds: 60
            periodSeconds: 30
          resources:
            requests: {cpu: 250m, memory: 1Gi}
            limits: {cpu: "1", memory: 2Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: mlflow
spec:
  selector: {app: mlflow}
  ports:
    - {name: http, port: 5000, targetPort: http}
