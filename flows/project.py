"""The project a flow runs on: its directory and its params."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prlp.config import Params, load_params

__all__ = ["project_params"]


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
