# Prefect deployments of PRLP for a process work pool (`prefect deploy --all` from the repository
# root, with PREFECT_API_URL pointing at a Prefect server; then `prefect worker start --pool prlp-process`).
# `prlp deploy apply` creates the same deployments (and the pool and the retrain concurrency limit)
# from Python; `prlp deploy serve` serves the nightly flow without a pool.
name: prlp
prefect-version: 3.9.4

# The worker runs the flows from this checkout (or the image's /opt/prlp): no build, no push.
build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $PRLP_PROJECT_DIR }}"

definitions:
  work_pool: &pool
    name: prlp-process
    work_queue_name: default
    job_variables:
      env:
        PREFECT_SERVER_ANALYTICS_ENABLED: "false"
        MLFLOW_DISABLE_TELEMETRY: "true"
        DVC_NO_ANALYTICS: "1"
  one_at_a_time: &one
    limit: 1
    collision_strategy: ENQUEUE

deployments:
  - name: prlp-nightly
    description: Ingest the landing zone's new bags, then retrain and gate if anything changed.
    entrypoint: flows/nightly.py:nightly
    tags: [prlp]
    parameters:
      project_dir: "."
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
        active: true
    concurrency_limit: *one
    work_pool: *pool

  - name: prlp-ingest
    description: Ingest new bags (tracks, quarantine, dvc add/push).
    entrypoint: flows/ingest.py:ingest
    tags: [prlp]
    parameters:
      project_dir: "."
    concurrency_limit: *one
    work_pool: *pool

  - name: prlp-retrain
    description: dvc repro, MLflow logging and registration, promotion gate.
    entrypoint: flows/retrain.py:retrain
    tags: [prlp]
    parameters:
      project_dir: "."
    concurrency_limit: *one
    work_pool: *pool
