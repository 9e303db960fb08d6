"""The on-disk format of a saved risk predictor: ``predictor.json``, checked before it is used.

:meth:`prlp.predictor.RiskPredictor.save` writes the file and
:meth:`~prlp.predictor.RiskPredictor.load` reads it through :func:`checked_config` and
:func:`feature_settings` (and :func:`ingest_settings`, the optional perception settings), so a
malformed or foreign file is refused with the key that is wrong instead of failing later inside
a prediction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel

from prlp import LEVELS
from prlp.config import FeatureParams, IngestParams
from prlp.errors import InputError, located

__all__ = ["FORMAT", "checked_config", "feature_settings", "ingest_settings"]

_S = TypeVar("_S", bound=BaseModel)

FORMAT = "prlp.predictor/1"
"""Format tag of ``predictor.json``."""


def checked_config(config: Any, directory: Path) -> dict[str, Any]:
    """``predictor.json`` with every key :meth:`RiskPredictor.load` reads checked (InputError)."""
    path = directory / "predictor.json"
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise InputError(located(path, "not a PRLP risk predictor"))

    def integer(v: Any, low: int) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= low

    def positive(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and v > 0

    min_obs = config.get("min_obs")
    checks = {
        "trajectory": (config.get("trajectory") in ("lstm", "cv"), "'lstm' or 'cv'"),
        "t_pred": (integer(config.get("t_pred"), 1), "an integer >= 1"),
        "fps": (positive(config.get("fps")), "a positive number"),
        "input_columns": (
            isinstance(config.get("input_columns"), list)
            and all(isinstance(c, str) for c in config["input_columns"]),
            "a list of column names",
        ),
        "min_obs": (integer(min_obs, 1), "an integer >= 1"),
        "max_obs": (
            integer(min_obs, 1)
            and integer(config.get("max_obs"), min_obs if isinstance(min_obs, int) else 1),
            "an integer >= min_obs",
        ),
        "ttc_cap_s": (positive(config.get("ttc_cap_s")), "a positive number"),
        "phi_ttc": (isinstance(config.get("phi_ttc"), bool), "true or false"),
        "view": (
            config.get("view") == "runtime",
            "'runtime' (causal inputs; a predictor saved without it read whole-track smoothing)",
        ),
        "features": (isinstance(config.get("features"), dict), "the feature settings"),
        "levels": (config.get("levels", list(LEVELS)) == list(LEVELS), f"{list(LEVELS)}"),
    }
    for key, (ok, what) in checks.items():
        if not ok:
            raise InputError(located(path, f"'{key}' must be {what} (got {config.get(key)!r})"))
    return config


def feature_settings(section: dict[str, Any], path: Path) -> FeatureParams:
    """The recorded ``features`` section as :class:`FeatureParams` (InputError naming the key)."""
    return _section(FeatureParams, section, "features", path)


def ingest_settings(section: Any, path: Path) -> IngestParams:
    """The recorded ``ingest`` section as :class:`IngestParams` (InputError naming the key)."""
    if not isinstance(section, dict):
        raise InputError(
            located(path, f"'ingest' must be the perception settings (got {section!r})")
        )
    return _section(IngestParams, section, "ingest", path)


def _section(cls: type[_S], section: dict[str, Any], key: str, path: Path) -> _S:
    from pydantic import ValidationError

    try:
        return cls.model_validate(section)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise InputError(located(path, f"'{key}.{where}': {first['msg']}")) from None
