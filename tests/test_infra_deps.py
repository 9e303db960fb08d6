"""Dependencies: declared where imported, pinned by the committed lock, installed from it."""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from prlp.paths import REPO_ROOT

PYPROJECT = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
LOCK = tomllib.loads((REPO_ROOT / "uv.lock").read_text())
UV = Path(sys.executable).parent / "uv"


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _declared(extras: tuple[str, ...] = ()) -> set[str]:
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"])
    for extra in extras:
        reqs += project["optional-dependencies"][extra]
    names = {_name(r).replace(".", "-") for r in reqs}
    # an extra that names a distribution declares it too: dask[distributed] -> distributed
    for req in reqs:
        match = re.search(r"\[([^\]]+)\]", req)
        if match:
            names |= {e.strip() for e in match.group(1).split(",")}
    return names


def _imports(folder: str) -> set[str]:
    names: set[str] = set()
    for file in (REPO_ROOT / folder).rglob("*.py"):
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in ("prlp", "flows")}


def _undeclared(folder: str, declared: set[str], optional: set[str] = frozenset()) -> list[str]:
    dists = md.packages_distributions()
    missing = []
    for module in sorted(_imports(folder) - optional):
        names = {d.lower().replace("_", "-").replace(".", "-") for d in dists.get(module, [])}
        if not names & declared:
            missing.append(f"{module} ({', '.join(sorted(names)) or 'not installed'})")
    return missing


def test_every_import_of_the_package_is_a_declared_dependency() -> None:
    # prefect_ray is optional: flows.runners turns its absence into a clear ConfigError;
    # compression.zstd is the Python 3.14 standard library (backports.zstd before it)
    missing = _undeclared("prlp", _declared(), optional={"compression"}) + _undeclared(
        "flows", _declared(), optional={"prefect_ray"}
    )
    assert missing == [], f"imported but not in [project] dependencies: {missing}"


def test_every_import_of_the_tests_is_declared_for_dev() -> None:
    local = {p.stem for p in (REPO_ROOT / "tests").rglob("*.py")} | {"tests", "faults"}
    missing = _undeclared("tests", _declared(("dev",)), optional=local)
    assert missing == [], f"imported by tests but not in the dev extra: {missing}"


def test_scikit_learn_has_an_upper_bound_and_torch_is_pinned() -> None:
    deps = {_name(r): r for r in PYPROJECT["project"]["dependencies"]}
    assert "<" in deps["scikit-learn"]  # skops files name scikit-learn's private modules
    assert deps["torch"].replace(" ", "") == "torch==2.13.0"


def test_the_lock_pins_every_package_and_matches_pyproject() -> None:
    proc = subprocess.run(
        [str(UV), "lock", "--check", "--offline"], cwd=REPO_ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr  # uv.lock is up to date with pyproject.toml
    packages = {p["name"]: p for p in LOCK["package"]}
    assert packages["torch"]["version"] == "2.13.0+cpu"  # the CPU wheel, no CUDA stack
    assert not any(name.startswith("nvidia-") for name in packages)
    assert all("version" in p for p in packages.values())
    for name in _declared(("dev",)):
        assert name in packages, f"{name} is declared but not locked"


def test_make_venv_installs_the_lock() -> None:
    text = (REPO_ROOT / "Makefile").read_text()
    recipe = text[text.index("$(STAMP): ") : text.index("\nlock:")]
    assert "uv.lock" in recipe.splitlines()[0]  # a lock change rebuilds the venv
    assert "uv sync --frozen" in recipe and "--compile-bytecode" in recipe
