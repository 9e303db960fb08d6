# PRLP image: the prlp package, the flows and the whole stack (CPU torch), used by the Prefect
# worker, the MLflow server and the Dask workers of infra/compose.yaml and the k8s manifests.
#   docker build -f infra/Dockerfile -t prlp:latest .
FROM python:3.11.11-slim-bookworm

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1 \
    MLFLOW_DISABLE_TELEMETRY=true \
    DVC_NO_ANALYTICS=1 \
    PREFECT_SERVER_ANALYTICS_ENABLED=false \
    DO_NOT_TRACK=1

# git: DVC and the lineage tags need it. Debian's stable security updates keep it current.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/prlp

# torch 2.13.0 CPU build first, from PyTorch's CPU wheel index (the default index resolves to a
# multi-GB CUDA build), so the layer is cached across code changes.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

# Every other package at its uv.lock version (the lock `make venv` installs), torch excepted
# (installed above from the CPU index; the lock names the local wheel folder of the dev machines).
COPY pyproject.toml uv.lock README.md ./
RUN pip install uv==0.13.15 \
    && uv export --frozen --no-dev --no-emit-project --no-emit-package torch --no-hashes \
        --no-header -o /tmp/requirements.lock \
    && pip install -r /tmp/requirements.lock boto3==1.44.5 dvc-s3==3.3.0 Flask-WTF==1.3.0 \
    && rm /tmp/requirements.lock
COPY prlp ./prlp
COPY flows ./flows
RUN pip install --no-deps .

COPY params.yaml prefect.yaml dvc.yaml .dvcignore ./
# the cluster stage depends on data/reference (risk.reference files; git-tracked)
COPY data/reference ./data/reference
COPY .dvc/config ./.dvc/config
COPY infra ./infra

RUN useradd --create-home --uid 10001 prlp \
    && mkdir -p /srv/prlp \
    && chown -R prlp:prlp /srv/prlp /opt/prlp
USER 10001

CMD ["prlp", "--help"]
