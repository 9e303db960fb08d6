# Shared project volume (params.yaml, dvc.yaml, data/, .prlp/) mounted by every flow-run Job and
# Dask worker at /srv/prlp. ReadWriteMany so Dask workers on several nodes can read the bags.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: prlp-project
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 200Gi
