"""The one subprocess runner of the project: git and DVC, with one error class.

Every ``git`` or ``dvc`` call of the flows, the demo, the tests' harness and the benchmarks goes
through :func:`run_command` (or its two :class:`Tool` shorthands ``run_git``, ``run_dvc``), so every
such call gets the same environment (:func:`dvc_env`) and fails the same way
(:class:`CommandError`, its message ending with the tail of the command's output).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from prlp.errors import PRLPError
from prlp.paths import REPO_ROOT

__all__ = [
    "THREAD_VARS",
    "CommandError",
    "Tool",
    "dvc_env",
    "run_command",
    "run_dvc",
    "run_git",
]

THREAD_VARS: tuple[str, ...] = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)
"""Thread-count variables pinned to 1 for reproducible numerics (the Makefile pins the same)."""

_TAIL_LINES = 15


class CommandError(PRLPError):
    """A git or DVC command failed; the message ends with the tail of its output.

    Attributes:
        returncode: The command's exit status (None when it timed out or could not start).
        output: Its captured stdout and stderr.
    """

    def __init__(self, message: str, returncode: int | None = None, output: str = "") -> None:
        super().__init__(message)
        self.returncode = returncode
        self.output = output


def dvc_env(root: str | Path = REPO_ROOT, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for running ``dvc`` (and the stage commands it starts) on a project.

    The venv's ``bin`` goes first on ``PATH`` (stage commands run the first ``prlp`` on PATH),
    analytics are off, DVC's site cache stays under ``<root>/.prlp/dvc-site-cache`` unless
    ``DVC_SITE_CACHE_DIR`` is set, and the BLAS/OpenMP thread counts are pinned to 1 (sums then
    do not depend on the core count) unless already set.

    Args:
        root: Project directory.
        base: Environment to start from (default: ``os.environ``).

    Returns:
        A new environment mapping.
    """
    env = dict(os.environ if base is None else base)
    env["DVC_NO_ANALYTICS"] = "1"
    env.setdefault("DVC_SITE_CACHE_DIR", str(Path(root).resolve() / ".prlp" / "dvc-site-cache"))
    for var in THREAD_VARS:
        env.setdefault(var, "1")
    venv_bin = str(Path(sys.executable).parent)
    parts = [p for p in env.get("PATH", "").split(os.pathsep) if p and p != venv_bin]
    env["PATH"] = os.pathsep.join([venv_bin, *parts])
    return env


@dataclass(frozen=True)
class Tool:
    """The one runner: ``tool(args)`` runs ``prefix + args`` (see :data:`run_command`).

    Attributes:
        prefix: The tool's command (``("git",)``; DVC as this interpreter's module; empty for
            :data:`run_command`, which runs ``args`` as given).
    """

    prefix: tuple[str, ...] = ()

    def __call__(
        self,
        args: Sequence[str],
        cwd: str | Path = REPO_ROOT,
        *,
        check: bool = True,
        timeout: float | None = None,
        env: Mapping[str, str] | None = None,
    ) -> subprocess.CompletedProcess[str]:
        """Run ``prefix + args`` in ``cwd`` with captured text output.

        Args:
            args: The command and its arguments.
            cwd: Working directory (the project).
            check: Raise :class:`CommandError` on a non-zero exit.
            timeout: Seconds before the command is killed (then always an error).
            env: Environment (default: :func:`dvc_env` of ``cwd``).

        Returns:
            The completed process.

        Raises:
            CommandError: The command failed (and ``check``), timed out or could not start.
        """
        args = [*self.prefix, *args]
        shown = " ".join(str(a) for a in args[:4])
        try:
            proc = subprocess.run(
                [str(a) for a in args],
                cwd=cwd,
                env=dict(env) if env is not None else dvc_env(cwd),
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired as exc:
            raise CommandError(f"`{shown}` timed out after {timeout:g} s in {cwd}") from exc
        except OSError as exc:
            raise CommandError(f"`{shown}` could not start in {cwd}: {exc}") from exc
        if check and proc.returncode != 0:
            output = (proc.stdout or "") + (proc.stderr or "")
            tail = "\n".join(output.strip().splitlines()[-_TAIL_LINES:])
            raise CommandError(
                f"`{shown}` failed in {cwd} (exit {proc.returncode}): {tail}",
                proc.returncode,
                output,
            )
        return proc


run_command = Tool()
"""Run a command (``args`` as given) in ``cwd``; see :meth:`Tool.__call__`."""

run_dvc = Tool((sys.executable, "-m", "dvc"))
"""Run ``dvc <args>`` with this interpreter's DVC; see :func:`run_command`."""

run_git = Tool(("git",))
"""Run ``git <args>``; see :func:`run_command`."""
