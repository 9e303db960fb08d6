"""A throw-away DVC project of the real pipeline on a small slice of the public data.

Used by ``tests/test_dvc*.py`` and ``benchmarks/repro_twice.sh``: copies the repository's
``dvc.yaml``, ``params.yaml``, DVC config and ignore files into a fresh git repository, points
``PRLP_SHARED_DATA`` at a few real KITTI sequences and one VCI-DUT clip copied into the temporary
folder, and runs the venv's real ``dvc``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from process_group import run_group

from prlp.config import set_dotted
from prlp.paths import REPO_ROOT
from prlp.pipeline.runner import dvc_env

VENV_BIN = Path(sys.executable).parent
DVC = VENV_BIN / "dvc"

PROJECT_FILES = (
    "dvc.yaml",
    "params.yaml",
    ".dvcignore",
    ".gitignore",
    ".dvc/config",
    ".dvc/.gitignore",
    ".dvc/plots/ade.json",
    "data/.gitignore",
    "data/README.md",
    "data/reference/README.md",
    "data/sensors.yaml",
)
"""Files of the repository a pipeline run needs (missing optional ones are skipped)."""

KITTI_SEQUENCES = ("0016", "0017")
"""KITTI sequences of the slice (the two with the most interacting pedestrians)."""

VCI_CLIPS = ("intersection_09",)
"""VCI-DUT clips of the slice."""

FAST: dict[str, Any] = {
    "datasets": ["kitti", "vci-dut"],
    "trajectory.epochs": 2,
    "trajectory.min_steps": 0,  # min_steps is applied now: keep the 2-epoch budget
    "trajectory.folds": 2,
    "trajectory.hidden_size": 16,
    "trajectory.t_pred_study": [1, 3, 5],
    "risk.folds": 2,
    "risk.trajectory": "served",  # what the gate must judge (the registry checks it)
    "risk.clustering.k_max": 5,
    "risk.clustering.exact_max_states": 1500,
    "risk.clustering.silhouette_sample": 500,
    "risk.clustering.nystrom_components": 100,
    "risk.classifier.kernels": ["linear", "gaussian"],
    "risk.classifier.folds": 2,
    "risk.classifier.max_train_states": 1000,
    "risk.classifier.speed_rows": 2000,
}
"""Overrides that keep a full pipeline run within about a minute on two cores."""

_RUNNING = re.compile(r"Running stage '([^']+)'")


def make_shared_slice(shared: Path, dest: Path) -> Path:
    """Copy a few real KITTI sequences and VCI-DUT clips into ``dest`` (a shared-data folder)."""
    kitti = dest / "kitti-tracking"
    for sub in ("label", "calib", "oxts"):
        (kitti / sub).mkdir(parents=True, exist_ok=True)
        for seq in KITTI_SEQUENCES:
            shutil.copy2(shared / "kitti-tracking" / sub / f"{seq}.txt", kitti / sub)
    vci = dest / "vci-dut" / "trajectories_filtered"
    vci.mkdir(parents=True, exist_ok=True)
    for clip in VCI_CLIPS:
        for kind in ("ped", "veh"):
            name = f"{clip}_traj_{kind}_filtered.csv"
            shutil.copy2(shared / "vci-dut" / "trajectories_filtered" / name, vci / name)
    (dest / "README.md").write_text("slice of the public data for the DVC tests\n")
    return dest


@dataclass
class Project:
    """A temporary DVC project and the environment to run it in."""

    root: Path
    env: dict[str, str]

    def run(
        self, *args: str, check: bool = True, timeout: float = 900, merge: bool = True
    ) -> subprocess.CompletedProcess[str]:
        """Run a command in the project (text output; stderr merged into stdout if ``merge``)."""
        proc = run_group(
            list(args),
            cwd=self.root,
            env=self.env,
            stderr=subprocess.STDOUT if merge else subprocess.PIPE,
            timeout=timeout,
        )
        if check and proc.returncode != 0:
            output = proc.stdout + (proc.stderr or "")
            raise AssertionError(f"{' '.join(args)} failed ({proc.returncode}):\n{output}")
        return proc

    def dvc(
        self, *args: str, check: bool = True, timeout: float = 900, merge: bool = True
    ) -> subprocess.CompletedProcess[str]:
        """Run the venv's real ``dvc``."""
        return self.run(str(DVC), *args, check=check, timeout=timeout, merge=merge)

    def git(self, *args: str) -> str:
        """Run git in the project."""
        return self.run("git", *args).stdout

    def commit(self, message: str) -> None:
        """Commit everything git does not ignore."""
        self.git("add", "-A")
        self.git("commit", "-q", "--allow-empty", "-m", message)

    def params(self) -> dict[str, Any]:
        """The project's params.yaml."""
        return yaml.safe_load((self.root / "params.yaml").read_text())

    def write_params(self, overrides: dict[str, Any]) -> None:
        """Apply dotted-key overrides to params.yaml."""
        data = self.params()
        for key, value in overrides.items():
            set_dotted(data, key, value)
        (self.root / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))

    def lock(self) -> dict[str, Any]:
        """The stages of dvc.lock."""
        return yaml.safe_load((self.root / "dvc.lock").read_text())["stages"]


def ran_stages(output: str) -> set[str]:
    """Names of the stages a ``dvc repro`` / ``dvc exp run`` output says it ran."""
    return set(_RUNNING.findall(output))


def new_project(
    dest: Path,
    shared: Path,
    overrides: dict[str, Any] | None = None,
    files: Sequence[str] = PROJECT_FILES,
) -> Project:
    """Create a git + DVC project of the pipeline in ``dest`` reading ``shared``.

    Args:
        dest: Empty or missing folder for the project.
        shared: Shared public data folder the project reads (PRLP_SHARED_DATA).
        overrides: Dotted-key params overrides (default :data:`FAST`).
        files: Repository files to copy.

    Returns:
        The project, with one commit holding the copied files.
    """
    dest.mkdir(parents=True, exist_ok=True)
    # the stages depend on the code they run (prlp/<package>): give the project a copy
    shutil.copytree(
        REPO_ROOT / "prlp", dest / "prlp", ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
    )
    for name in files:
        src = REPO_ROOT / name
        if src.exists():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    env = dvc_env(dest)
    env["DVC_SITE_CACHE_DIR"] = str(dest.parent / f"{dest.name}.dvc-site-cache")
    env["PRLP_SHARED_DATA"] = str(shared)
    env["PRLP_HOME"] = str(dest / ".prlp")
    # run the project's copy of the code (the console script would import the live repository,
    # which may change while the project runs): code deps then match the code that ran
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(dest), env.get("PYTHONPATH")) if p)
    env["GIT_AUTHOR_NAME"] = env["GIT_COMMITTER_NAME"] = "prlp-test"
    env["GIT_AUTHOR_EMAIL"] = env["GIT_COMMITTER_EMAIL"] = "prlp-test@example.invalid"
    env.pop("DVC_ROOT", None)
    project = Project(dest, env)
    project.git("init", "-q", "-b", "main")
    if not (dest / ".dvc" / "config").exists():
        project.dvc("init", "-q")
    project.write_params(FAST if overrides is None else overrides)
    if not (dest / "data" / "sensors.yaml").exists():
        (dest / "data").mkdir(exist_ok=True)
        (dest / "data" / "sensors.yaml").write_text("{}\n")
    project.commit("pipeline files")
    return project


def python_env_note() -> str:
    """Which interpreter the stages will find first on PATH (for failure messages)."""
    return os.pathsep.join(dvc_env()["PATH"].split(os.pathsep)[:1])
