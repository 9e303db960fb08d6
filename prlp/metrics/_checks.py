"""The type checks every metrics parser shares (:mod:`prlp.metrics`, module doc: ``lenient``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from prlp.errors import InputError, located

T = TypeVar("T")


class _Where:
    """A file and a dotted key inside it, for error messages (``lenient``: see module doc)."""

    def __init__(self, path: Path | None, key: str = "", *, lenient: bool = False) -> None:
        self.path, self.key, self.lenient = path, key, lenient

    def __truediv__(self, key: object) -> _Where:
        return _Where(
            self.path, f"{self.key}.{key}" if self.key else str(key), lenient=self.lenient
        )

    def fail(self, problem: str) -> InputError:
        where = f"key '{self.key}': " if self.key else ""
        return InputError(located(self.path, where + problem))


def _number(value: Any, where: _Where) -> float | None:
    """A JSON number as float (None stays None); strings and booleans are errors."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        if where.lenient:
            return None
        raise where.fail(f"expected a number, got {type(value).__name__} {value!r}")
    try:
        return float(value)
    except OverflowError:
        if where.lenient:
            return None
        raise where.fail("a number beyond the float range") from None


def _mapping(value: Any, where: _Where, *, required: bool = True) -> Mapping[str, Any]:
    if value is None and not required:
        return {}
    if not isinstance(value, Mapping):
        if where.lenient:
            return {}
        raise where.fail(f"expected an object, got {type(value).__name__}")
    return value


def _numbers(value: Any, where: _Where) -> tuple[float, ...]:
    if not isinstance(value, list):
        if where.lenient:
            return ()
        raise where.fail(f"expected a list of numbers, got {type(value).__name__}")
    out = []
    for i, item in enumerate(value):
        number = _number(item, where / i)
        out.append(math.nan if number is None else number)
    return tuple(out)


def _required(entry: Mapping[str, Any], key: str, where: _Where) -> float:
    """The number under ``key`` (raises when absent, even when lenient)."""
    value = _number(entry.get(key), where / key)
    if value is None:
        raise (where / key).fail("missing")
    return value


def _views(
    entry: Mapping[str, Any], where: _Where, parse: Callable[[Any, _Where], T]
) -> dict[str, T]:
    """The further views of an entry (``"views": {name: entry}``), each parsed like the entry."""
    block = _mapping(entry.get("views"), where / "views", required=False)
    return {str(name): parse(view, where / "views" / name) for name, view in block.items()}


def _str_or_none(value: Any, where: _Where) -> str | None:
    if value is None or isinstance(value, str):
        return value
    if where.lenient:
        return None
    raise where.fail(f"expected a string, got {type(value).__name__} {value!r}")
