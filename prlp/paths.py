"""Well-known locations: the repository root, the shared public data, the work directory."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path:
    """Folder of the public datasets: ``$PRLP_SHARED_DATA``, else ``../shared/data``."""
    env = os.environ.get("PRLP_SHARED_DATA")
    return Path(env).resolve() if env else (REPO_ROOT.parent / "shared" / "data").resolve()


def work_dir() -> Path:
    """Where embedded stores live (MLflow sqlite, DVC remote): ``$PRLP_HOME`` or ``./.prlp``."""
    return Path(os.environ.get("PRLP_HOME", ".prlp")).resolve()
