"""What ``params.yaml`` fails to document: every key present, every leaf with a comment."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from prlp.config import flatten, load_params

__all__ = ["params_gaps"]

_LINE = re.compile(r"^(\s*)([A-Za-z_][\w-]*):(.*)$")


def _present_keys(raw: dict[str, Any]) -> set[str]:
    present: set[str] = set()

    def walk(prefix: str, node: dict[str, Any]) -> None:
        for key, value in node.items():
            dotted = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, dict) and value:
                walk(dotted, value)
            else:
                present.add(dotted)

    walk("", raw)
    return present


def params_gaps(path: str | Path) -> list[str]:
    """What params.yaml fails to document: every key must be in the file, with a comment.

    DVC tracks only the keys written in params.yaml (a stage declaring a key missing there
    fails), and the file is the documentation of every tunable: each leaf key needs a ``#``
    comment on its line (meaning, unit, the paper's value).

    Args:
        path: The params file.

    Returns:
        One line per gap: ``missing: trajectory.ensemble (default 1)`` for a key the config
        model has but the file lacks, ``no comment: a.b (line N)`` for an undocumented key.
    """
    path = Path(path)
    text = path.read_text()
    present = _present_keys(yaml.safe_load(text) or {})
    gaps = [
        f"missing: {key} (default {value!r})"
        for key, value in flatten(load_params(path)).items()
        if key not in present and not any(key.startswith(p + ".") for p in present)
    ]
    stack: list[tuple[int, str]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        match = _LINE.match(line)
        if not match:
            continue
        indent, key, rest = len(match.group(1)), match.group(2), match.group(3)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [key])
        value = rest.split("#", 1)[0].strip()
        if value:  # a leaf (scalar or inline list)
            if "#" not in rest:
                gaps.append(f"no comment: {dotted} (line {number})")
        else:
            stack.append((indent, key))
    return gaps
