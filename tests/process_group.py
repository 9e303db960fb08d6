"""Run a test's long subprocess in its own process group, killed whole when it times out.

``subprocess.run(..., timeout=...)`` kills only the process it started: a timed-out ``prlp demo``,
``dvc repro`` or the production set-up script would leave its servers, stage commands and fold
workers running, slowing every later test (and the script's cleanup trap would never run).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from typing import Any


def run_group(cmd: list[str], *, timeout: float, **kwargs: Any) -> subprocess.CompletedProcess[str]:
    """``subprocess.run(cmd, text=True, timeout=timeout, **kwargs)`` in a new session.

    On a timeout the whole group gets SIGTERM (a shell runs its ``trap``), then SIGKILL after
    15 s, and :class:`subprocess.TimeoutExpired` is raised with the output so far.
    """
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    with subprocess.Popen(cmd, text=True, start_new_session=True, **kwargs) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGTERM)
            try:
                out, err = proc.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                out, err = proc.communicate()
            raise subprocess.TimeoutExpired(cmd, timeout, output=out, stderr=err) from None
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _signal_group(proc: subprocess.Popen[str], sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)
