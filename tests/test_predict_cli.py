"""``prlp predict``: a tracks or features table + a saved predictor → risk table + figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from prlp import LEVELS
from prlp.schema import TRACKS, probability_column

PRLP = [sys.executable, "-m", "prlp.cli"]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    from test_registry_support import make_predictor

    root = tmp_path_factory.mktemp("predict")
    predictor, features = make_predictor(lstm=False)
    return predictor.save(root / "predictor"), features


def test_predict_tracks_table_gives_risk_sequences_and_timelines(saved, tmp_path: Path) -> None:
    directory, features = saved
    tracks = tmp_path / "tracks.parquet"
    features[TRACKS.names].to_parquet(tracks)
    out, figures = tmp_path / "risk.parquet", tmp_path / "figures"
    done = subprocess.run(
        [
            *PRLP,
            "predict",
            str(tracks),
            "--model",
            str(directory),
            "-o",
            str(out),
            "--figures",
            str(figures),
            "--max-figures",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    risk = pd.read_parquet(out)
    assert set(risk["k"]) == {1, 2, 3}
    assert set(risk["level"]) <= set(LEVELS)
    probabilities = risk[[probability_column(level) for level in LEVELS]].sum(axis=1)
    assert probabilities.between(0.99, 1.01).all()
    assert risk["track_id"].nunique() == features["track_id"].nunique()
    assert len(list(figures.glob("timeline_*.png"))) == 2


def test_predict_features_table_is_used_as_is(saved, tmp_path: Path) -> None:
    directory, features = saved
    table = tmp_path / "features.parquet"
    features.to_parquet(table)
    out = tmp_path / "risk.parquet"
    done = subprocess.run(
        [*PRLP, "predict", str(table), "--model", str(directory), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    risk = pd.read_parquet(out)
    per_track = features.groupby("track_id").size()
    # every state with at least min_obs (4) history gets t_pred rows
    assert len(risk) == int(((per_track - 3).clip(lower=0) * 3).sum())


def test_predict_bad_model_is_one_clear_line(tmp_path: Path) -> None:
    table = tmp_path / "t.parquet"
    pd.DataFrame({"x": [1.0]}).to_parquet(table)
    done = subprocess.run(
        [*PRLP, "predict", str(table), "--model", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert done.stderr.strip().count("\n") == 0
    assert "neither an MLflow model URI nor a saved predictor folder" in done.stderr
