"""The project a flow runs on: its directory and its params."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prlp.config import Params, load_params
from prlp.errors import ConfigError, located

__all__ = ["RUN_TIME_SECTIONS", "project_params", "retrain_params"]


def project_params(
    root: Path, params_file: str | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Params of the project at ``root``.

    ``params_file``, else ``<root>/params.yaml`` if present, else the embedded defaults;
    ``overrides`` (dotted keys) on top. Validation and error messages are
    :func:`prlp.config.load_params`'s.
    """
    if params_file:
        return load_params(Path(params_file), overrides)
    return load_params(root / "params.yaml", overrides, missing_ok=True)


RUN_TIME_SECTIONS = ("ingest", "orchestration", "mlflow")
"""Sections no DVC stage reads: a retrain may override them (how it runs, where it logs)."""


def retrain_params(
    root: Path, params_file: str | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Params of a retrain: those ``dvc repro`` builds the models with, and nothing else.

    ``dvc repro`` reads ``<root>/params.yaml``; the retrain logs these params to MLflow and gates
    on ``gate``, so another file or an override of a section the stages or the gate read would
    put params on the run that did not build its models (or loosen the gate of this run only).

    Raises:
        ConfigError: ``params_file`` is not ``<root>/params.yaml``, or an override is outside
            :data:`RUN_TIME_SECTIONS`.
    """
    pipeline_file = root / "params.yaml"
    if params_file and Path(params_file).resolve() != pipeline_file.resolve():
        raise ConfigError(
            located(
                params_file,
                f"a retrain reads {pipeline_file}, the file dvc repro builds the models with; "
                "try a variant with `dvc exp run -S key=value` instead",
            )
        )
    built = [key for key in overrides or {} if key.split(".")[0] not in RUN_TIME_SECTIONS]
    if built:
        raise ConfigError(
            f"retrain overrides {', '.join(sorted(built))}: dvc repro and the gate read "
            f"{pipeline_file}, so only {', '.join(RUN_TIME_SECTIONS)} may be overridden; "
            "change params.yaml (or use `dvc exp run -S`)"
        )
    return project_params(root, None, overrides)
