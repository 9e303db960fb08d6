"""The retrain's run report: built from the project's outputs, logged to the real MLflow run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.config import load_params
from prlp.io import write_json, write_parquet


def _features(dataset: str, n_tracks: int = 3, n: int = 12) -> pd.DataFrame:
    rows = []
    for track in range(n_tracks):
        for i in range(n):
            t = i / 6.5
            rows.append(
                {
                    "dataset": dataset,
                    "scene": f"s{track % 2}",
                    "track_id": f"{dataset}-{track}",
                    "frame": i,
                    "t": t,
                    "x": 10.0 - t,
                    "y": 1.0 + 0.1 * track,
                    "ego_speed": 5.0,
                    "ego_yaw_rate": 0.0,
                    "source": "test",
                    "vx": -1.0,
                    "vy": 0.0,
                    "ttc": float(np.clip(10.0 - t, 0, 10)),
                }
            )
    df = pd.DataFrame(rows)
    for col in ("x", "y", "vx", "vy", "ttc"):  # the causal (runtime) view beside the paper view
        df[f"{col}_c"] = df[col]
    return df


def _project(root: Path, datasets: list[str]) -> None:
    for ds in datasets:
        write_parquet(_features(ds), root / "data" / "processed" / ds / "features.parquet")
    metrics = root / "metrics"
    write_json({ds: {"t_pred": 2, "t_pred_study": [1, 2], "ade": {"lstm": [0.1, 0.2],
                "cv": [0.2, 0.3]}, "fde": {"lstm": [0.1, 0.3], "cv": [0.2, 0.4]}}
                for ds in datasets}, metrics / "trajectory.json")  # fmt: skip
    write_json({ds: {"accuracy": 0.8, "labels": ["Dangerous", "Alert"],
                "confusion": [[3, 1], [0, 4]], "error": {"Dangerous": 0.25, "Alert": 0.0}}
                for ds in datasets}, metrics / "risk.json")  # fmt: skip


@pytest.fixture
def mlflow_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    from mlflow import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("PRLP_HOME", str(tmp_path / ".prlp"))
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("report-test", artifact_location=str(tmp_path / "artifacts"))
    return client.create_run(exp).info.run_id


def test_report_is_built_from_the_project_and_logged_to_the_run(
    tmp_path: Path, mlflow_run: str
) -> None:
    from mlflow import MlflowClient

    from flows.run_report import build_run_report

    root = tmp_path / "proj"
    _project(root, ["kitti", "vci-dut"])
    params = load_params(None, {"datasets": ["kitti", "vci-dut"]})
    gate = {"promote": False, "reason": "kitti Dangerous miss rate 0.25 vs 0.05: FAILED"}
    report = build_run_report(root, params, mlflow_run, gate)
    assert report == root / "reports" / "report.html"
    page = report.read_text()
    assert "kitti Dangerous miss rate 0.25 vs 0.05: FAILED" in page
    assert mlflow_run in page and "data:image/png;base64," in page  # the distribution figure
    stats = json.loads((root / "reports" / "stats.json").read_text())
    assert set(stats) == {"table_i", "paper_table_i", "quantiles", "inputs"}  # one layout
    assert (
        set(stats["table_i"]) == {"kitti", "vci-dut"} and stats["table_i"]["kitti"]["tracks"] == 3
    )
    assert stats["inputs"] == [
        f"data/processed/{ds}/features.parquet" for ds in ("kitti", "vci-dut")
    ]
    assert json.loads((root / "reports" / "gate.json").read_text()) == gate
    client = MlflowClient()
    logged = [a.path for a in client.list_artifacts(mlflow_run, "report")]
    assert logged == ["report/report.html"]


def test_stats_command_writes_the_same_layout(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from prlp.cli import app

    path = tmp_path / "features.parquet"
    write_parquet(_features("kitti"), path)
    result = CliRunner().invoke(app, ["stats", str(path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    stats = json.loads((tmp_path / "out" / "stats.json").read_text())
    assert set(stats) == {"table_i", "paper_table_i", "quantiles", "inputs"}
    assert stats["inputs"] == [str(path)]
    assert (tmp_path / "out" / "feature_distributions.png").stat().st_size > 0
