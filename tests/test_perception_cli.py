"""``prlp perception evaluate`` / ``train-classifier``: real subprocesses, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import shared_subdir

PRLP = [sys.executable, "-m", "prlp.cli"]


def _run(*args: str, timeout: int = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*PRLP, "perception", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.shared_data
def test_evaluate_kitti_frames_writes_detection_figures(shared_data: Path, tmp_path: Path) -> None:
    folder = shared_subdir(shared_data, "sensors")
    out = tmp_path / "kitti.json"
    done = _run("evaluate", "--kitti", str(folder), "--lidar-only", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "kitti lidar" in done.stdout and "recall" in done.stdout
    result = json.loads(out.read_text())
    assert result["held_out"] is True and result["max_range_m"] == 25.0
    pooled = result["lidar"]["pooled"]
    assert pooled["gt"] >= 15 and pooled["frames"] >= 9
    assert pooled["recall"] >= 0.85 and pooled["rmse"] <= 0.3, pooled
    assert {row["name"] for row in result["lidar"]["frames"]} >= {
        "kitti-object-viskittiwaymo-000076/training/velodyne/000076"
    }


def test_evaluate_a_simulated_bag_scores_tracks_against_its_truth(tmp_path: Path) -> None:
    from prlp.sim.drive import write_drive

    bag = write_drive(tmp_path / "drive.mcap", "crossing", "mcap", seed=3, duration_s=4.0)
    out = tmp_path / "tracks.json"
    done = _run("evaluate", "--bag", str(bag), "--max-distance", "0.75", "-o", str(out))
    assert done.returncode == 0, done.stderr
    m = json.loads(out.read_text())["tracks"]
    assert m["gt"] > 0 and m["recall"] >= 0.9 and m["precision"] >= 0.9, m
    assert m["idsw"] == 0 and m["rmse"] <= 0.2


def test_evaluate_without_a_source_or_with_a_missing_folder_is_one_line(tmp_path: Path) -> None:
    done = _run("evaluate")
    assert done.returncode == 1 and done.stderr.strip().count("\n") == 0
    assert "exactly one of --kitti, --bag or --tracks" in done.stderr
    done = _run("evaluate", "--kitti", str(tmp_path / "nope"))
    assert done.returncode == 1 and "nope: not a folder" in done.stderr


@pytest.mark.shared_data
def test_evaluate_a_folder_of_pedestrian_free_frames_only_is_refused(
    shared_data: Path, tmp_path: Path
) -> None:
    from prlp.perception.kitti_raw import NEGATIVE_DRIVES

    drive = NEGATIVE_DRIVES[0]
    (tmp_path / drive).symlink_to(shared_subdir(shared_data, "sensors") / drive)
    done = _run("evaluate", "--kitti", str(tmp_path), "--lidar-only", "--shipped")
    assert done.returncode == 1, done.stdout
    assert "no labelled KITTI object frame found" in done.stderr


@pytest.mark.shared_data
def test_train_classifier_writes_a_json_model(shared_data: Path, tmp_path: Path) -> None:
    folder = shared_subdir(shared_data, "sensors")
    out = tmp_path / "model.json"
    done = _run("train-classifier", str(folder), "-o", str(out))
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert doc["kind"] == "logistic" and doc["info"]["leave_one_frame_out"]["pooled"]["gt"] >= 15
