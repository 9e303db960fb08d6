"""Operations layer: DVC pipeline plumbing and the one git/DVC subprocess runner.

* :mod:`prlp.pipeline.runner` — :func:`run_command`, :func:`run_dvc`, :func:`run_git`,
  :func:`dvc_env` (single-thread BLAS pins, ``DVC_SITE_CACHE_DIR``), :class:`CommandError`.
* :mod:`prlp.pipeline.sources` — the datasets the pipeline knows and the ``sources`` stage.
* :mod:`prlp.pipeline.stages` — the ``import``, ``merge`` and ``summary`` stage bodies.
* :mod:`prlp.pipeline.params_check` — params.yaml completeness and comments.

The stages are run by ``dvc.yaml`` through the ``prlp`` CLI (``prlp pipeline ...``). This layer
sits above the core library and below the flows: it imports no Prefect, MLflow or CLI code.
"""

from __future__ import annotations

from prlp.pipeline.runner import THREAD_VARS, CommandError, dvc_env, run_command, run_dvc, run_git
from prlp.pipeline.sources import EXTERNAL, PARTITIONS, SOURCES, Source, link_source, source_dir

__all__ = [
    "EXTERNAL",
    "PARTITIONS",
    "SOURCES",
    "THREAD_VARS",
    "CommandError",
    "Source",
    "dvc_env",
    "link_source",
    "run_command",
    "run_dvc",
    "run_git",
    "source_dir",
]
