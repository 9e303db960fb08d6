"""Prefect flows of PRLP: thin orchestration over :mod:`prlp` functions.

``ingest`` (new bags → tracks → data version), ``retrain`` (``dvc repro`` → MLflow → gate),
``nightly`` (both, deployed on a cron). The library knows nothing of Prefect.
"""
