"""PRLP: pedestrian spatiotemporal risk-level prediction for intelligent vehicles.

The library is plain functions and estimators; Prefect flows (``flows/``) and DVC stages
(``dvc.yaml``) are thin callers of it. Heavy dependencies (torch, mlflow, prefect) are imported
lazily by the modules that need them so that ``import prlp`` and ``prlp --help`` stay fast.
"""

__version__ = "0.1.0"

LEVELS: tuple[str, ...] = ("Independently Safe", "Jointly Safe", "Dangerous", "Alert")
"""The paper's four risk-level names, in the canonical order used by every table and metric."""
