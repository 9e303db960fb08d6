# Values of the Prefect Helm chart `prefect-worker` (chart repo: PrefectHQ/prefect-helm).
#   helm install prlp-worker prefect/prefect-worker -n prlp -f infra/k8s/prefect-worker-values.yaml
# The worker creates the Kubernetes work pool `prlp-k8s` with infra/k8s/base-job-template.json and
# starts one Job per flow run from the PRLP image.
worker:
  image:
    repository: prefecthq/prefect
    prefectTag: 3.9.4-python3.11-kubernetes
  apiConfig: selfHostedServer
  selfHostedServerApiConfig:
    apiUrl: http://prefect-server.prlp.svc.cluster.local:4200/api
  config:
    workPool: prlp-k8s
    type: kubernetes
    baseJobTemplate:
      existingConfigMapName: prlp-base-job-template   # kubectl create configmap ... (README step 5)
  resources:
    requests: {cpu: 100m, memory: 256Mi}
    limits: {cpu: 500m, memory: 1Gi}

serviceAccount:
  create: true
  name: prlp-worker
