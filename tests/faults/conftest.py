"""Fixtures of the fault suite: the bad-bag corpus (built once a session), a saved predictor.

Fault tests that run a flow use ``prefect_harness`` of ``tests/conftest.py``: one ephemeral
Prefect API server for the session, shared with ``tests/test_flows.py``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from faults.corpus import BadBag, base_bags, build_corpus, sensors_file

os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"


@dataclass(frozen=True)
class Corpus:
    """The base drives, the sensors file and the damaged bags."""

    bases: dict[str, Path]
    sensors: Path
    bad: list[BadBag]


@pytest.fixture(scope="session")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    root = tmp_path_factory.mktemp("corpus")
    bases = base_bags(root / "base")
    return Corpus(bases, sensors_file(root / "sensors.yaml"), build_corpus(root / "bad", bases))


@pytest.fixture(scope="session")
def registry_setup(tmp_path_factory):
    """A small saved RiskPredictor (constant-velocity + SVM) and three metrics folders."""
    from test_registry_support import make_predictor, risk_metrics, write_metrics_dir

    root = tmp_path_factory.mktemp("registry")
    pred, _ = make_predictor(lstm=False)
    predictor = pred.save(root / "predictor")
    good = write_metrics_dir(root / "good", risk_metrics(0.02, 0.10, 0.90))
    better = write_metrics_dir(root / "better", risk_metrics(0.01, 0.05, 0.95))
    worse = write_metrics_dir(root / "worse", risk_metrics(0.20, 0.10, 0.80))
    return root, predictor, good, better, worse
