"""The demo's throw-away project: git + DVC repository, params, local remote, embedded stores.

:func:`prepare_workspace` (re)creates the folder (only one carrying :data:`MARKER` is ever
deleted) with a copy of the code the DVC stages run, the repository's pipeline files, the
params with the demo's overrides, ``git init``, ``dvc init`` and a DVC remote in a local folder.
:func:`embedded_environment` points MLflow, Prefect and DVC at stores inside it.
:func:`public_source` links a public dataset folder for ``--data kitti|vci PATH``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from prlp.config import REFERENCE_DIR
from prlp.errors import ConfigError, InputError, located
from prlp.paths import REPO_ROOT

__all__ = [
    "MARKER",
    "PROJECT_FILES",
    "embedded_environment",
    "prepare_workspace",
    "public_source",
]

MARKER = ".prlp-demo"
"""File that marks a folder as a demo workspace (the only kind the demo deletes)."""

PROJECT_FILES: tuple[str, ...] = (
    "dvc.yaml",
    "params.yaml",
    ".dvcignore",
    ".gitignore",
    ".dvc/plots/ade.json",
    "data/.gitignore",
    "data/README.md",
    "data/sensors.yaml",
)
"""Repository files the workspace's pipeline needs (missing optional ones are skipped)."""


def prepare_workspace(workdir: Path, overrides: Mapping[str, Any]) -> Path:
    """(Re)create the demo project: pipeline files, code, git repo, ``dvc init``, local remote.

    Args:
        workdir: Folder of the workspace; an existing one must be an earlier demo workspace.
        overrides: Dotted-key params overrides written into the workspace's ``params.yaml``.

    Returns:
        The absolute workspace path.

    Raises:
        ConfigError: ``workdir`` exists and is not a demo workspace, or the repository's
            pipeline files are missing (``prlp`` not installed from a source checkout).
    """
    import yaml

    from prlp.config import set_dotted

    root = workdir.resolve()
    if not (REPO_ROOT / "dvc.yaml").exists():
        raise ConfigError(f"{REPO_ROOT}: no dvc.yaml (the demo needs a source checkout of prlp)")
    if root.exists():
        if not (root / MARKER).exists() and any(root.iterdir()):
            raise ConfigError(
                located(root, f"exists and is not a demo workspace (no {MARKER}): pick another")
            )
        shutil.rmtree(root)
    root.mkdir(parents=True)
    (root / MARKER).write_text("prlp demo workspace: deleted and recreated by `prlp demo`\n")
    # the stages depend on the code they run (prlp/<package> in dvc.yaml): give them a copy
    shutil.copytree(
        REPO_ROOT / "prlp", root / "prlp", ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
    )
    for name in PROJECT_FILES:
        if (REPO_ROOT / name).exists() and not name.startswith(".dvc/"):
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / name, root / name)
    # every reference level definition a risk.reference override may name (a cluster stage dep)
    shutil.copytree(REPO_ROOT / REFERENCE_DIR, root / REFERENCE_DIR, dirs_exist_ok=True)
    params = yaml.safe_load((root / "params.yaml").read_text()) or {}
    for dotted, value in overrides.items():
        set_dotted(params, dotted, value)
    header = "# prlp demo: the repository's params.yaml with the demo's overrides (flows/demo)\n"
    (root / "params.yaml").write_text(header + yaml.safe_dump(params, sort_keys=False))
    from prlp.config import load_params

    load_params(root / "params.yaml")  # a bad override fails now, not minutes later in a stage
    with (root / ".gitignore").open("a") as fh:
        fh.write(f"{MARKER}\n/prlp/\n")
    _git(root, "init", "-q", "-b", "main")
    _git(root, "config", "user.name", "prlp demo")
    _git(root, "config", "user.email", "demo@prlp.invalid")
    from prlp.pipeline.runner import run_dvc

    run_dvc(["init", "-q"], root)
    for name in PROJECT_FILES:  # DVC's own folder exists only now
        if (REPO_ROOT / name).exists() and name.startswith(".dvc/"):
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / name, root / name)
    run_dvc(["config", "cache.type", "hardlink,copy"], root)  # no 2nd copy of the bags
    run_dvc(["remote", "add", "--default", "demo", ".prlp/dvc-remote"], root)
    (root / ".prlp" / "dvc-remote").mkdir(parents=True)
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "demo project: pipeline files and params")
    return root


def _git(root: Path, *args: str) -> str:
    from prlp.pipeline.runner import run_git

    return run_git(list(args), root).stdout


@contextlib.contextmanager
def embedded_environment(root: Path, shared: Path | None = None) -> Iterator[dict[str, str]]:
    """Point MLflow, Prefect and DVC at stores inside the workspace (restored afterwards).

    MLflow: ``sqlite:///<root>/.prlp/mlflow.db`` (artifacts in ``.prlp/mlartifacts``); Prefect:
    the ephemeral API with ``PREFECT_HOME=<root>/.prlp/prefect`` (``PREFECT_API_URL`` unset);
    DVC: site cache in ``.prlp``, no analytics. ``shared`` sets ``PRLP_SHARED_DATA``.
    """
    home = root / ".prlp"
    debug = os.environ.get("PRLP_DEBUG") == "1"
    env = {
        "PRLP_HOME": str(home),
        "MLFLOW_TRACKING_URI": f"sqlite:///{home / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "MLFLOW_LOGGING_LEVEL": "INFO" if debug else "ERROR",
        "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false",
        "PREFECT_HOME": str(home / "prefect"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "600",  # a loaded 2-core machine
        # flow and task logs go to the API (the Prefect UI shows them), not to the console:
        # the demo prints one line per stage instead (--debug shows Prefect's console too)
        "PREFECT_LOGGING_LEVEL": "INFO",
        "PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "INFO" if debug else "CRITICAL",
        "DVC_NO_ANALYTICS": "1",
        "DVC_SITE_CACHE_DIR": str(home / "dvc-site-cache"),
        "DO_NOT_TRACK": "1",
    }
    if shared is not None:
        env["PRLP_SHARED_DATA"] = str(shared)
    saved = {key: os.environ.get(key) for key in [*env, "PREFECT_API_URL"]}
    os.environ.update(env)
    os.environ.pop("PREFECT_API_URL", None)
    try:
        yield env
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def public_source(root: Path, dataset: str, path: Path) -> Path:
    """Make ``path`` the pipeline's source of a public dataset (a link under ``.prlp/shared``).

    Args:
        root: The workspace.
        dataset: Pipeline dataset name (``kitti``, ``vci-dut``, ``vci-citr``).
        path: The dataset folder.

    Returns:
        The shared-data folder to use as ``PRLP_SHARED_DATA``.

    Raises:
        InputError: ``path`` is not a folder.
    """
    from prlp.pipeline.sources import SOURCES

    if not path.is_dir():
        raise InputError(located(path, f"no such dataset folder (for {dataset})"))
    shared = root / ".prlp" / "shared"
    shared.mkdir(parents=True, exist_ok=True)
    (shared / SOURCES[dataset].folder).symlink_to(path.resolve(), target_is_directory=True)
    return shared
