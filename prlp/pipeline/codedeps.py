"""The code a DVC stage runs, from its command line: what ``dvc.yaml`` must declare as deps.

A stage command ``prlp <group> <command> ...`` runs :mod:`prlp.cli`, which imports every command
module (their top-level imports only: the commands import their libraries inside the function),
then the one command function, whose imports pull in the library. :func:`stage_code` follows
those imports statically (``ast``; every ``import`` anywhere in a library module counts, so the
answer over-approximates, never under-approximates) and returns the module files. Importing
``prlp.a.b`` runs ``prlp/__init__.py`` and ``prlp/a/__init__.py`` too, and a package whose
``__init__`` defines a module ``__getattr__`` (lazy imports) counts as importing all its modules.

``tests/test_dvc_params.py`` checks that every stage of ``dvc.yaml`` declares (as a file or a
folder holding it) every module its command runs, so ``dvc repro`` reruns a stage whenever any
code it runs changed.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from functools import cache
from pathlib import Path

from prlp.paths import REPO_ROOT

__all__ = ["CLI_MODULES", "covered", "module_file", "stage_code"]

PACKAGE = "prlp"

CLI_MODULES: tuple[str, ...] = ("prlp.cli", "prlp.commands")
"""What every ``prlp`` command imports before its own function (with the command modules)."""


def module_file(name: str, root: Path = REPO_ROOT) -> Path | None:
    """The file of a ``prlp`` module (package ``__init__.py`` included); None if not one."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = root.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _imports(nodes: Iterable[ast.AST], root: Path) -> set[str]:
    """``prlp`` modules imported by ``nodes`` (``from a import b``: ``a``, ``a.b`` if a module)."""
    names: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    out: set[str] = set()
    for name in names:
        if module_file(name, root) is None:
            continue
        parts = name.split(".")
        out.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return out


def _tree(file: Path) -> ast.Module:
    return ast.parse(file.read_text(), str(file))


@cache
def _module_imports(name: str, root: Path) -> frozenset[str]:
    file = module_file(name, root)
    if file is None:
        return frozenset()
    tree = _tree(file)
    found = _imports(ast.walk(tree), root)
    lazy = any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in tree.body)
    if file.name == "__init__.py" and lazy:
        for sub in sorted(file.parent.rglob("*.py")):
            rel = sub.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            found.add(".".join(parts))
    return frozenset(found - {name})


def _top_level(tree: ast.Module) -> list[ast.AST]:
    """Nodes outside any function body."""
    out: list[ast.AST] = []
    todo: list[ast.AST] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            continue
        out.append(node)
        todo.extend(ast.iter_child_nodes(node))
    return out


def _function(tree: ast.Module, name: str, file: Path) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name == name:
            return node
    raise ValueError(f"{file}: no function {name!r}")


def stage_code(module: str, function: str, root: Path = REPO_ROOT) -> set[str]:
    """The module files a ``prlp`` command function runs (the CLI's own files included).

    Args:
        module: The command function's module (``prlp.commands.risk``).
        function: Its name (``cluster``).
        root: Repository (or project copy) holding ``prlp/``.

    Returns:
        File paths relative to ``root`` (``prlp/risk/clustering.py``, ``prlp/io.py``, ...).
    """
    cli_files = [root / "prlp" / "cli.py", *sorted((root / "prlp" / "commands").glob("*.py"))]
    seen: set[str] = {"prlp", "prlp.cli", "prlp.commands"}
    seen |= {f"prlp.commands.{f.stem}" for f in cli_files[1:] if f.stem != "__init__"}
    todo: set[str] = set()
    for file in cli_files:
        todo |= _imports(_top_level(_tree(file)), root)
    own = module_file(module, root)
    if own is None:
        raise ValueError(f"{module}: not a module of {root / PACKAGE}")
    todo |= _imports(ast.walk(_function(_tree(own), function, own)), root)
    todo -= seen
    while todo:
        name = todo.pop()
        seen.add(name)
        todo |= set(_module_imports(name, root)) - seen
    files = {module_file(name, root) for name in seen}
    return {f.relative_to(root).as_posix() for f in files if f is not None}


def covered(file: str, deps: Iterable[str]) -> bool:
    """Whether a file path is one of ``deps`` or inside a folder of ``deps``."""
    return any(file == d or file.startswith(d.rstrip("/") + "/") for d in deps)
