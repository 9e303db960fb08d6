"""The project a flow runs on: its directory and its params."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from prlp.config import Params, load_params
from prlp.errors import ConfigError


def project_params(
    root: Path, params_file: str | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Params of the project at ``root``.

    ``params_file``, else ``<root>/params.yaml`` if present, else the embedded defaults;
    ``overrides`` (dotted keys) on top.
    """
    if params_file:
        return load_params(Path(params_file), overrides)
    path = root / "params.yaml"
    if path.exists():
        return load_params(path, overrides)
    raw: dict[str, Any] = {}
    for dotted, value in (overrides or {}).items():
        node = raw
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    try:
        return Params.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(f"params overrides: {exc.errors()[0]['msg']}") from exc
