#!/bin/sh
# Prefect worker of the compose stack: seed the project volume from the image once, create the
# work pool, the retrain concurrency limit and the deployments, then poll the pool.
set -eu
if [ ! -f /srv/prlp/params.yaml ]; then
  cp -r /opt/prlp/. /srv/prlp/
  cd /srv/prlp
  git init -q && git config user.email prlp@localhost && git config user.name prlp
  [ -f .dvc/.gitignore ] || dvc init -q --force
  dvc remote add --force --default minio s3://dvc/prlp
  dvc remote modify minio endpointurl "$AWS_ENDPOINT_URL"
  git add -A && git commit -q -m "project seeded from the PRLP image"
fi
cd /srv/prlp
prlp deploy apply --project /srv/prlp
exec prefect worker start --pool "${PRLP_WORK_POOL:-prlp-process}" --type process
