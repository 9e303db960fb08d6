# Values of the Prefect Helm chart `prefect-server` (chart repo: PrefectHQ/prefect-helm).
#   helm install prefect-server prefect/prefect-server -n prlp -f infra/k8s/prefect-server-values.yaml
# The database is the team PostgreSQL (same one as MLflow), not the chart's bundled one.
server:
  image:
    repository: prefecthq/prefect
    prefectTag: 3.9.4-python3.11
  uiConfig:
    prefectUiApiUrl: https://prefect.example.org/api
  env:
    - name: PREFECT_SERVER_ANALYTICS_ENABLED
      value: "false"
  resources:
    requests: {cpu: 500m, memory: 1Gi}
    limits: {cpu: "1", memory: 2Gi}

# External PostgreSQL: a Secret `prefect-db` with key `connection-string` =
#   postgresql+asyncpg://prlp:<password>@postgres.prlp.svc:5432/prefect
secret:
  create: false
  name: prefect-db
postgresql:
  enabled: false

service:
  type: ClusterIP
  port: 4200

ingress:
  enabled: false   # expose through your ingress controller with TLS and authentication
