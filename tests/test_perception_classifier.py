"""The LiDAR pedestrian classifier: a safe JSON file, retrained here on the shared real frames.

The retrained model must reproduce the shipped one's decisions closely, and its held-out
(leave-one-frame-out) figures on the real KITTI frames must hold: each frame is scored by a
model fitted without it (threshold included), so these are not training-set numbers. The
pedestrian-free KITTI raw drive trains as real negatives and is held out as one group; the
threshold is the one with the best held-out F1; simulated people have heads and some simulated
objects are see-through.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_subdir

from prlp.config import LidarParams
from prlp.errors import InputError
from prlp.perception import classifier, kitti_raw, lidar, sim_scenes
from prlp.perception import train_classifier as tc
from prlp.perception.kitti_object import read_frame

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
        shipped = classifier.load()
        b = shipped.probability(scan.clusters.columns) >= shipped.threshold
        agree += int((a == b).sum())
        total += len(a)
    assert total > 50 and agree / total >= 0.95
    assert again.threshold in tc.THRESHOLDS and again.threshold == classifier.load().threshold
    held = model.info["leave_one_frame_out"]["pooled"]
    assert held["gt"] >= 15  # pedestrians within 25 m in the camera view
    assert held["recall"] >= 0.85, held
    assert held["rmse"] <= 0.3, held
    # The pedestrian-free drive trained (as negatives) and was scored held out.
    assert len(model.info["trained_on"]["negative_frames"]) == 10
    assert model.info["leave_one_frame_out"]["with_negatives"]["frames"] == held["frames"] + 10


def test_simulated_sensors_give_labelled_clusters_of_both_classes() -> None:
    samples = tc.sim_samples(0, LidarParams(), scenes_per_sensor=1)
    assert samples.y.sum() >= 15 and (samples.y == 0).sum() >= 20
    assert len({g.split("/")[1] for g in samples.group}) == len(tc.SENSORS)
    assert np.isfinite(samples.x).all()


@pytest.mark.shared_data
def test_the_pedestrian_free_drive_is_read_as_one_held_out_group(shared_data: Path) -> None:
    folder = shared_subdir(shared_data, SENSORS)
    frames = kitti_raw.negative_frames(folder)
    assert len(frames) == 10 and all(not f.objects for f in frames)
    assert {kitti_raw.holdout_group(f.name) for f in frames} == set(kitti_raw.NEGATIVE_DRIVES)
    labelled = tc.real_frames(folder)
    assert all(kitti_raw.holdout_group(f.name) == f.name for f in labelled)
    assert len(frames[0].points) > 100_000 and frames[0].camera.width == 1242
    # Its clusters in the camera's view are all negatives.
    samples = tc.Samples.concat([tc.frame_samples(f, LidarParams()) for f in frames])
    assert len(samples.y) >= 50 and (samples.y == 0).all() and samples.real.all()


@pytest.mark.shared_data
def test_the_threshold_is_the_one_with_the_best_held_out_f1(shared_data: Path) -> None:
    folder = shared_subdir(shared_data, SENSORS)
    scan = sorted(folder.rglob("000005.bin"))[0]  # one labelled pedestrian at 24.6 m
    frame = read_frame(scan, image=False, root=folder)
    (ped,) = [o.xy for o in frame.objects if o.kind == "Pedestrian"]
    real = tc.RealFrame(frame, tc.Samples.concat([]), None, frame.name)  # type: ignore[arg-type]
    # The pedestrian found at 0.9, a stray detection 3.7 m nearer at 0.62: the best threshold
    # drops the stray one and keeps the pedestrian.
    xy = np.array([ped, 0.85 * ped])
    assert tc.choose_threshold([(real, xy, np.array([0.9, 0.62]))]) == 0.65
    # Both at 0.9: no threshold separates them, the lowest one is kept.
    assert tc.choose_threshold([(real, xy, np.array([0.9, 0.9]))]) == 0.5
    # The pedestrian only at 0.55: recall wins over dropping a stray detection at 0.6.
    assert tc.choose_threshold([(real, xy, np.array([0.55, 0.6]))]) == 0.5
    # The simulated F1 counts as much as the real one.
    sim_f1 = {t: (1.0 if t <= 0.55 else 0.0) for t in tc.THRESHOLDS}
    assert tc.choose_threshold([(real, xy, np.array([0.9, 0.62]))], sim_f1) == 0.5


def test_simulated_people_narrow_at_the_head_and_some_objects_are_see_through() -> None:
    rng = np.random.default_rng(0)
    peds = np.array([[10.0, 0.0, 0.25, 1.7], [12.0, 3.0, 0.2, 1.5]])
    cyl = sim_scenes.person_cylinders(rng, peds, 1.8, head_share=1.0)
    assert len(cyl) == 4  # a body and a head each
    body, head = cyl[:2], cyl[2:]
    assert np.allclose(body[:, 4], sim_scenes.SHOULDER_RATIO * peds[:, 3] - 1.8)
    assert np.allclose(head[:, 4], peds[:, 3] - 1.8) and (head[:, 2] < body[:, 2]).all()
    plain = sim_scenes.person_cylinders(
        rng, peds, 1.8, head_share=0.0
    )  # one cylinder each, to the top
    assert len(plain) == 2 and np.allclose(plain[:, 4], peds[:, 3] - 1.8)
    samples = tc.sim_samples(0, LidarParams(), scenes_per_sensor=1)
    fill = samples.x[:, tc.FEATURES.index("log_fill")]
    # See-through shrubs, hedges and bicycles give sparse negatives; people are never so sparse.
    assert (fill[samples.y == 0] < -1.0).sum() >= 3
    assert not (fill[samples.y == 1] < -1.0).any()
