"""The real CLI (subprocess): prlp import / features / stats, and one clear line per bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import shared_subdir
from test_datasets import write_vci_clip

from prlp.config import FeatureParams, ImportParams
from prlp.datasets import load_vci
from prlp.features import compute_features
from prlp.io import write_parquet

PRLP = Path(sys.executable).with_name("prlp")


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``prlp`` in ``cwd`` (a folder without params.yaml: built-in defaults apply)."""
    return subprocess.run(
        [str(PRLP), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def assert_one_error_line(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("prlp: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]


def assert_nothing_written(out: Path) -> None:
    assert not out.exists()
    if out.parent.exists():
        assert not [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


@pytest.fixture
def no_rule_params(tmp_path: Path) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text("features:\n  interaction:\n    enabled: false\n")
    return path


@pytest.fixture
def tracks_file(tmp_path: Path) -> Path:
    """A small VCI clip in tmp_path/clips and its tracks table (made in-process)."""
    write_vci_clip(tmp_path / "clips")
    return write_parquet(load_vci(tmp_path / "clips", ImportParams()), tmp_path / "tracks.parquet")


def test_import_features_stats_on_a_small_clip(tmp_path: Path, no_rule_params: Path) -> None:
    write_vci_clip(tmp_path / "clips")
    tracks_file = tmp_path / "interim" / "tracks.parquet"
    proc = run("import", "vci", tmp_path / "clips", "-o", tracks_file, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "2 tracks" in proc.stdout
    features = tmp_path / "processed" / "features.parquet"
    proc = run("features", tracks_file, "-o", features, "--params", no_rule_params, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    df = pd.read_parquet(features)
    assert df["track_id"].nunique() == 2 and set(df.columns) >= {"vx", "vy", "ttc"}
    np.testing.assert_allclose(np.diff(df.loc[df["frame"] < 3, "t"].iloc[:3]), 1 / 6.5)
    out_dir = tmp_path / "stats"
    proc = run("stats", features, "-o", out_dir, "--params", no_rule_params, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "vci-dut" in proc.stdout and str(len(df)) in proc.stdout
    summary = json.loads((out_dir / "stats.json").read_text())
    assert summary["table_i"]["vci-dut"]["tracks"] == 2
    assert summary["table_i"]["vci-dut"]["rate_fps"] == pytest.approx(6.5)
    assert (out_dir / "feature_distributions.png").read_bytes()[:4] == b"\x89PNG"
    assert (out_dir / "stats.csv").read_text().startswith("dataset,tracks,points,rate_fps")


def test_default_interaction_rule_drops_the_passing_pedestrian(
    tmp_path: Path, tracks_file: Path
) -> None:
    # The pedestrian stands 3 m and 5 m beside the two cars' paths: no interaction.
    out = tmp_path / "f.parquet"
    proc = run("features", tracks_file, "-o", out, cwd=tmp_path)
    assert_one_error_line(proc, str(tracks_file), "no track passes the interaction rule")
    assert_nothing_written(out)


def test_wrong_path(tmp_path: Path) -> None:
    out = tmp_path / "out.parquet"
    proc = run("import", "kitti", tmp_path / "nope", "-o", out, cwd=tmp_path)
    assert_one_error_line(proc, "nope", "no such KITTI folder")
    proc = run("features", tmp_path / "nope.parquet", "-o", out, cwd=tmp_path)
    assert_one_error_line(proc, "nope.parquet", "no such file")
    assert_nothing_written(out)


def test_empty_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.parquet"
    empty.write_bytes(b"")
    out = tmp_path / "out.parquet"
    assert_one_error_line(
        run("features", empty, "-o", out, cwd=tmp_path), "empty.parquet", "file is empty"
    )
    write_vci_clip(tmp_path / "clips")
    csv = tmp_path / "clips" / "intersection_01_traj_ped_filtered.csv"
    csv.write_text("")
    assert_one_error_line(
        run("import", "vci", tmp_path / "clips", "-o", out, cwd=tmp_path), csv.name, "file is empty"
    )
    assert_nothing_written(out)


def test_missing_column(tmp_path: Path, tracks_file: Path) -> None:
    bad = tmp_path / "no_x.parquet"
    pd.read_parquet(tracks_file).drop(columns=["x"]).to_parquet(bad)
    out = tmp_path / "out.parquet"
    out.write_text("previous result")  # a failed run must leave an existing output alone
    assert_one_error_line(
        run("features", bad, "-o", out, cwd=tmp_path), "no_x.parquet", "missing column(s) x"
    )
    assert out.read_text() == "previous result"
    veh = tmp_path / "clips" / "intersection_01_traj_veh_filtered.csv"
    pd.read_csv(veh).drop(columns=["psi_est"]).to_csv(veh, index=False)
    out2 = tmp_path / "out2.parquet"
    assert_one_error_line(
        run("import", "vci", tmp_path / "clips", "-o", out2, cwd=tmp_path),
        veh.name,
        "missing column(s) psi_est",
    )
    assert_nothing_written(out2)


def test_nan_positions(tmp_path: Path, tracks_file: Path) -> None:
    bad = tmp_path / "nan.parquet"
    df = pd.read_parquet(tracks_file)
    df.loc[5, "y"] = np.nan
    df.to_parquet(bad)
    out = tmp_path / "out.parquet"
    assert_one_error_line(
        run("features", bad, "-o", out, cwd=tmp_path), "nan.parquet", "column y has 1 missing"
    )
    ped = tmp_path / "clips" / "intersection_01_traj_ped_filtered.csv"
    table = pd.read_csv(ped)
    table.loc[3, "x_est"] = np.nan
    table.to_csv(ped, index=False)
    assert_one_error_line(
        run("import", "vci", tmp_path / "clips", "-o", out, cwd=tmp_path),
        ped.name,
        "column x_est has 1 NaN/non-numeric value(s) (first on line 5)",
    )
    assert_nothing_written(out)


def test_kitti_public_import_and_stats(shared_data: Path, tmp_path: Path) -> None:
    tracks = tmp_path / "kitti.tracks.parquet"
    src = shared_subdir(shared_data, "kitti-tracking")
    proc = run("import", "kitti", src, "-o", tracks, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (pd.read_parquet(tracks)["x"] > 0).all()
    features = write_parquet(
        compute_features(pd.read_parquet(tracks), FeatureParams()), tmp_path / "f.parquet"
    )
    df = pd.read_parquet(features)
    proc = run("stats", features, "-o", tmp_path / "stats", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in proc.stdout.splitlines() if "│ kitti" in line)
    assert str(df["track_id"].nunique()) in row and str(len(df)) in row and "6.50" in row
