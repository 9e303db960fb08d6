"""The LiDAR pedestrian classifier: a safe JSON file, retrained here on the shared real frames.

The retrained model must reproduce the shipped one's decisions closely, and its held-out
(leave-one-frame-out) figures on the real KITTI frames must hold: each frame is scored by a
model fitted without it, so these are not training-set numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_subdir

from prlp.config import LidarParams
from prlp.errors import InputError
from prlp.perception import classifier, lidar
from prlp.perception import train_classifier as tc

SENSORS = "sensors"


def test_shipped_model_is_plain_json_with_its_training_record() -> None:
    doc = json.loads(classifier.SHIPPED.read_text())
    assert doc["kind"] == "logistic" and doc["features"] == list(tc.FEATURES)
    model = classifier.load()
    assert len(model.coef) == len(model.features) == len(model.mean)
    assert model.info["trained_on"]["real_positive"] >= 10  # fitted on real frames too
    assert set(model.info["trained_on"]["sim_sensors"]) == set(tc.SENSORS)


def test_broken_model_files_are_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"bad\.json"):
        classifier.load(bad)
    short = tmp_path / "short.json"
    doc = classifier.load().to_json()
    doc["coef"] = doc["coef"][:-1]
    short.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="disagree"):
        classifier.load(short)
    with pytest.raises(InputError, match="not found"):
        classifier.load(tmp_path / "missing.json")


@pytest.mark.shared_data
def test_retraining_on_the_shared_frames_reproduces_the_model_and_holds_out(
    shared_data: Path, tmp_path: Path
) -> None:
    folder = shared_subdir(shared_data, SENSORS)
    params = LidarParams()
    model = tc.train(folder, params, seed=42)
    path = model.save(tmp_path / "model.json")
    again = classifier.load(path)
    assert again.features == tc.FEATURES
    # Same decisions as the shipped model on every real frame's clusters.
    agree = total = 0
    for frame in tc.real_frames(folder):
        scan = lidar.segment(frame.points, frame.lidar_to_base, params, 30.0)
        a = again.probability(scan.clusters.columns) >= again.threshold
        b = classifier.load().probability(scan.clusters.columns) >= 0.5
        agree += int((a == b).sum())
        total += len(a)
    assert total > 50 and agree / total >= 0.95
    held = model.info["leave_one_frame_out"]["pooled"]
    assert held["gt"] >= 15  # pedestrians within 25 m in the camera view
    assert held["recall"] >= 0.85, held
    assert held["rmse"] <= 0.3, held


def test_simulated_sensors_give_labelled_clusters_of_both_classes() -> None:
    samples = tc.sim_samples(0, LidarParams(), scenes_per_sensor=1)
    assert samples.y.sum() >= 15 and (samples.y == 0).sum() >= 20
    assert len({g.split("/")[1] for g in samples.group}) == len(tc.SENSORS)
    assert np.isfinite(samples.x).all()
