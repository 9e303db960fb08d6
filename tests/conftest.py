"""Shared fixtures: the public data folder, isolated stores per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from prlp.paths import shared_data_dir

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The public datasets folder (``$PRLP_SHARED_DATA``); skips the test where it is absent."""
    path = shared_data_dir()
    if not (path / "README.md").exists():
        pytest.skip(f"public datasets not found at {path} (set PRLP_SHARED_DATA)")
    return path


def shared_subdir(shared: Path, name: str) -> Path:
    """A dataset folder under the shared data, skipping the test when it is missing."""
    path = shared / name
    if not path.exists():
        pytest.skip(f"{name} not found under {shared}")
    return path
