"""The demo's summary: what a night did, read back from the project, for a safety reviewer.

A night is read from a project folder written here (tables and metrics files in their real
formats) and the retrain flow's result; the registry is a real local MLflow store.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from rich.console import Console
from test_registry_support import naming, risk_metrics, write_metrics_dir

from flows.demo.collect import collect_night
from flows.demo.summary import DemoSummary, NightSummary, describe_level
from flows.demo.summary import print_summary as print_demo_summary
from flows.retrain import RetrainResult
from prlp.report.safety import naming_problem

DATASET = "kitti"


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A project folder with the tables and the four metrics files of one dataset."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    for stage, name in (("interim", "tracks"), ("processed", "features")):
        folder = tmp_path / "data" / stage / DATASET
        folder.mkdir(parents=True)
        pd.DataFrame({"track_id": ["a", "a", "b"], "scene": ["s1", "s1", "s2"]}).to_parquet(
            folder / f"{name}.parquet"
        )
    write_metrics_dir(tmp_path / "metrics", risk_metrics(0.01, 0.05, 0.9, datasets=(DATASET,)))
    (tmp_path / "metrics" / "clustering.json").write_text(json.dumps(naming((DATASET,))))
    return tmp_path


def night_of(project: Path, promoted: bool = True) -> NightSummary:
    gate = {"checks": [{"dataset": DATASET, "name": "accuracy >= floor", "value": 0.9,
                        "limit": 0.5, "passed": True}]}  # fmt: skip
    retrain = RetrainResult("run-1", "3", promoted, "every threshold is met", gate=gate)
    ingest = SimpleNamespace(ingested=["b1"], quarantined={})  # the ingest flow's summary
    result = SimpleNamespace(ingest=ingest, retrain=retrain)
    night = NightSummary(night=1)
    collect_night(night, project, DATASET, result)
    return night


def printed(night: NightSummary, project: Path) -> str:
    console = Console(record=True, width=240)
    print_demo_summary(DemoSummary(workspace=project, dataset=DATASET, nights=[night]), console)
    return console.export_text()


def test_a_night_reads_the_gate_the_tables_and_the_metrics(project: Path) -> None:
    night = night_of(project)
    assert (night.version, night.promoted, night.champion) == ("3", True, None)
    assert (night.pedestrians, night.states) == (2, 3)
    assert night.risk["model"]["accuracy"] == 0.9 and night.ade and night.naming_ok is True
    assert not night.unread and not night.naming_problem


def test_an_unreadable_metrics_file_keeps_the_gate_verdict_and_the_rest(project: Path) -> None:
    (project / "metrics" / "trajectory.json").unlink()
    night = night_of(project)
    assert night.promoted and night.version == "3" and night.checks  # the verdict survives
    assert night.risk["model"]["accuracy"] == 0.9  # so do the files after the missing one
    assert list(night.unread) == ["metrics/trajectory.json"]
    text = printed(night, project)
    assert "prlp-risk v3 promoted" in text and "trajectory.json" in text and "not read" in text


def test_level_names_the_gate_would_refuse_are_flagged_as_the_gate_sees_them(
    project: Path,
) -> None:
    clustering = naming((DATASET,))
    entry = clustering[DATASET]
    entry["k"] = 5  # the verdict says ok, but five clusters are not the four levels
    entry["levels"]["Alert #4"] = {"cluster": 4, "ttc": 3.0, "x": 20.0, "y": 2.0}
    (project / "metrics" / "clustering.json").write_text(json.dumps(clustering))
    night = night_of(project, promoted=False)
    assert night.naming_ok is False and "K=5" in night.naming_problem
    assert "K=5" in printed(night, project)
    assert naming_problem(naming((DATASET,))[DATASET]) == ""
    missing = naming((DATASET,), ok=False)[DATASET]
    assert naming_problem(missing) == "No cluster satisfies the guard of: Alert"


def test_a_second_cluster_of_a_level_is_described_as_that_level() -> None:
    centroid = {"x": 20.0, "y": 2.0, "vx": -3.0, "vy": 0.0, "ttc": 3.0}
    words = describe_level("Alert #4", centroid)
    assert "a second Alert cluster" in words and "collision course" in words
    assert "no level" in describe_level("Cluster 7", centroid)


def test_the_summary_says_which_pedestrians_the_risk_numbers_score(project: Path) -> None:
    risk_file = project / "metrics" / "risk.json"
    content = json.loads(risk_file.read_text())
    content[DATASET]["protocol"] = {"population": {"kept_share": 0.587, "rule": "r"}}
    risk_file.write_text(json.dumps(content))
    night = night_of(project)
    assert night.scored_share == 0.587
    assert "chosen with their whole track as in the paper: 59% of the states" in printed(
        night, project
    )
