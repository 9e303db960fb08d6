"""DVC and git from the flows, run in the project directory.

Every command goes through the one runner of the operations layer
(:func:`prlp.pipeline.runner.run_command`): this interpreter's DVC (``python -m dvc``), the
venv first on ``PATH``, the single-thread BLAS pins and ``DVC_SITE_CACHE_DIR`` of
:func:`prlp.pipeline.runner.dvc_env`, and one error class, :class:`CommandError`. Nothing here
fails an ingest because there is no repository, git or remote: it says so in a warning.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from prlp.pipeline.runner import CommandError, run_dvc, run_git

__all__ = [
    "CommandError",
    "VersionReport",
    "dvc",
    "git",
    "has_remote",
    "is_dvc_repo",
    "is_git_repo",
    "pipeline_changed",
    "version_data",
]

log = logging.getLogger("prlp.flows")


@dataclass
class VersionReport:
    """What happened to the data version after an ingest.

    Attributes:
        added: Paths given to ``dvc add``.
        pushed: Whether ``dvc push`` ran and succeeded.
        commit: The git commit made, if any.
        warnings: Why a step was skipped.
    """

    added: list[str] = field(default_factory=list)
    pushed: bool = False
    commit: str | None = None
    warnings: list[str] = field(default_factory=list)


def dvc(args: list[str], cwd: Path, timeout: float | None = None) -> str:
    """Run ``dvc --wait-for-lock <args>`` in ``cwd``; return its stdout.

    A flow waits for the repository lock of another DVC command (an ingest's ``dvc add`` while a
    retrain runs ``dvc repro``) instead of failing on it.

    Raises:
        CommandError: Non-zero exit; the message ends with the last lines of its output.
    """
    return run_dvc(["--wait-for-lock", *args], cwd, timeout=timeout).stdout


def git(args: list[str], cwd: Path, timeout: float | None = None) -> str:
    """Run ``git <args>`` in ``cwd``; return its stdout.

    Raises:
        CommandError: Non-zero exit; the message ends with the last lines of its output.
    """
    return run_git(args, cwd, timeout=timeout).stdout


def is_dvc_repo(root: Path) -> bool:
    """Whether ``root`` is (inside) a DVC repository."""
    return any((p / ".dvc").is_dir() for p in (root, *root.parents))


def is_git_repo(root: Path) -> bool:
    """Whether ``root`` is inside a git work tree."""
    if shutil.which("git") is None:
        return False
    try:
        return git(["rev-parse", "--is-inside-work-tree"], root).strip() == "true"
    except CommandError:
        return False


def has_remote(root: Path) -> bool:
    """Whether the DVC repository has a default remote."""
    try:
        return bool(dvc(["remote", "default"], root).strip())
    except CommandError:
        return False


def version_data(
    root: Path,
    targets: list[Path],
    *,
    push: bool,
    git_commit: bool,
    message: str,
    fallback_remote: Path | None = None,
    timeout: float | None = None,
) -> VersionReport:
    """``dvc add`` the targets, optionally commit the ``.dvc`` files to git, and push.

    Args:
        root: Project directory.
        targets: Folders or files to version (existing ones only are added).
        push: Push the new data version to the default DVC remote.
        git_commit: Commit the ``.dvc`` files (and their ``.gitignore``) to git.
        message: Git commit message.
        fallback_remote: Folder made the default remote (in ``.dvc/config.local``, so the
            shared config is untouched) when the repository has none: the embedded default.
        timeout: Seconds each ``dvc`` command may take, its wait for the repository lock
            included (None: no limit).

    Returns:
        A report; every skipped step has a warning (no DVC repo, no git, no remote).

    Raises:
        CommandError: ``dvc add``, ``git commit`` or ``dvc push`` failed or timed out.
    """
    report = VersionReport()
    if not is_dvc_repo(root):
        report.warnings.append(f"{root} is not a DVC repository: data not versioned")
        return report
    existing = [t for t in targets if t.exists()]
    if not existing:
        return report
    report.added = [t.relative_to(root).as_posix() for t in existing]
    dvc(["add", "--quiet", *report.added], root, timeout)
    if git_commit:
        report.commit = _git_commit(root, existing, message, report)
    if push:
        if not has_remote(root) and fallback_remote is not None:
            fallback_remote.mkdir(parents=True, exist_ok=True)
            remote = ["remote", "add", "--local", "--default", "embedded", str(fallback_remote)]
            dvc(remote, root, timeout)
        if has_remote(root):
            # push by .dvc file: DVC does not resolve an output path under a folder that a
            # pipeline stage also writes into (data/interim/tracks beside data/interim/<ds>)
            dvc(["push", "--quiet", *(f"{a}.dvc" for a in report.added)], root, timeout)
            report.pushed = True
        else:
            report.warnings.append("no default DVC remote: data version not pushed")
    for warning in report.warnings:
        log.warning(warning)
    return report


def _git_commit(root: Path, targets: list[Path], message: str, report: VersionReport) -> str | None:
    if not is_git_repo(root):
        report.warnings.append(f"{root} is not a git repository: .dvc files not committed")
        return None
    files = []
    for target in targets:
        for candidate in (
            target.with_name(target.name + ".dvc"),
            target.parent / ".gitignore",
        ):
            if candidate.exists() and not _ignored(root, candidate):
                files.append(candidate.relative_to(root).as_posix())
    if not files:
        report.warnings.append("the .dvc files are git-ignored: nothing committed")
        return None
    git(["add", "--", *sorted(set(files))], root)
    staged = git(["diff", "--cached", "--name-only", "--", *files], root).strip()
    if not staged:
        return None
    git(["commit", "--quiet", "-m", message, "--", *sorted(set(files))], root)
    return git(["rev-parse", "HEAD"], root).strip()


def _ignored(root: Path, path: Path) -> bool:
    return run_git(["check-ignore", "-q", str(path)], root, check=False).returncode == 0


ALWAYS_CHANGED = ["always changed"]
"""What ``dvc status`` says of an ``always_changed: true`` stage (the ``sources`` links)."""


def pipeline_changed(root: Path) -> bool:
    """Whether a stage of the pipeline would rerun on ``dvc repro`` (True if it cannot tell)."""
    try:
        return bool(stale_stages(root))
    except (CommandError, ValueError):
        return True


def stale_stages(root: Path) -> list[str]:
    """The stages ``dvc repro`` would rerun, leaving out the ``always_changed`` ones.

    ``.dvc`` files (``data/raw.dvc``: data the ingest versions) are not stages and are left
    out. An ``always_changed`` stage (``sources``: it links data outside the repository, which DVC
    cannot watch) is always reported by ``dvc status``, so it says nothing by itself. When it is
    all that is reported, those stages alone are reproduced (cheap: they write a marker of what
    is behind the link) and the status asked again: a stage below them is then reported when
    the data behind a link changed, and nothing is when the pipeline is up to date.

    Raises:
        CommandError: ``dvc status`` or ``dvc repro`` failed.
        ValueError: ``dvc status --json`` gave no JSON object.
    """
    status = _status(root)
    always = sorted(name for name, state in status.items() if state == ALWAYS_CHANGED)
    if always and len(always) == len(status):
        dvc(["repro", "--single-item", *always], root)
        status = _status(root)
    return sorted(name for name, state in status.items() if state != ALWAYS_CHANGED)


def _status(root: Path) -> dict:
    """``dvc status --json`` of the pipeline's stages (``.dvc`` data files left out)."""
    status = json.loads(dvc(["status", "--json"], root) or "{}")
    if not isinstance(status, dict):
        raise ValueError(f"dvc status --json gave {type(status).__name__}, not an object")
    return {name: state for name, state in status.items() if not name.endswith(".dvc")}
