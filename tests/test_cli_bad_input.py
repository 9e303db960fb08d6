"""The real CLI (subprocess) on bad input: one clear line naming the file, no output left behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.config import load_params
from prlp.errors import ConfigError, InputError
from prlp.io import atomic_path, write_parquet

PRLP = Path(sys.executable).with_name("prlp")


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``prlp`` in ``cwd`` (no params.yaml there: built-in defaults apply)."""
    return subprocess.run(
        [str(PRLP), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("prlp: error: "), proc.stderr
    return lines[0]


def test_infinite_or_binary_params_are_config_errors(tmp_path: Path) -> None:
    inf = tmp_path / "inf.yaml"
    inf.write_text("features:\n  fps: .inf\n")
    with pytest.raises(ConfigError, match=r"inf\.yaml.*features\.fps"):
        load_params(inf)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match=r"bin\.yaml: not a text \(UTF-8\) params file"):
        load_params(binary)


def test_an_output_onto_a_folder_or_under_a_file_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(InputError, match="is a directory, not an output file"):
        write_parquet(pd.DataFrame({"a": [1]}), folder)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"), atomic_path(blocker / "x.p"):
        pass
    assert blocker.read_text() == "x" and [p.name for p in folder.iterdir()] == []


def test_train_classifier_refuses_a_folder_without_labelled_frames(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "model.json"
    line = one_error_line(run("perception", "train-classifier", empty, "-o", out, cwd=tmp_path))
    assert "empty: no labelled KITTI object frame found" in line
    assert not out.exists()


def test_trajectory_train_refuses_a_horizon_below_one(tmp_path: Path) -> None:
    done = run("trajectory", "train", tmp_path / "f.parquet", "--t-pred", "0", cwd=tmp_path)
    assert done.returncode == 2 and "--t-pred" in done.stderr


def test_perception_evaluate_names_a_table_without_its_columns(tmp_path: Path) -> None:
    tracks = tmp_path / "tracks.parquet"
    truth = tmp_path / "truth.parquet"
    table = pd.DataFrame({"frame": [0], "track_id": ["a"], "x": [1.0], "y": [np.float64(0)]})
    write_parquet(table.drop(columns="frame"), tracks)
    write_parquet(table, truth)
    line = one_error_line(
        run("perception", "evaluate", "--tracks", tracks, "--truth", truth, cwd=tmp_path)
    )
    assert "tracks.parquet: missing column(s) frame" in line
    text = tmp_path / "text.parquet"
    text.write_text("not parquet")
    write_parquet(table, tracks)
    line = one_error_line(
        run("perception", "evaluate", "--tracks", tracks, "--truth", text, cwd=tmp_path)
    )
    assert "text.parquet: not a readable Parquet file" in line


def test_predict_refuses_a_figures_path_that_is_a_file_before_writing(tmp_path: Path) -> None:
    figures = tmp_path / "figures"
    figures.write_text("x")
    out = tmp_path / "risk.parquet"
    args = ("predict", tmp_path / "f.parquet", "-m", tmp_path, "-o", out, "--figures", figures)
    line = one_error_line(run(*args, cwd=tmp_path))
    assert "figures: is a file, not a folder for the figures" in line
    assert not out.exists()
