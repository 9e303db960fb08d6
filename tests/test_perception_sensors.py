"""One detector across sensors: 16, 32, 64 and 128 beams, mounted 1.1–2.0 m high (simulated).

Each sensor sees the same street: a 15 cm kerb up to a sidewalk on the left, people on the road
and on the sidewalk at 4–22 m, poles and a parked car. Every person is found within 0.3 m of
their centre, and neither the kerb, the poles nor the car is taken for a person.
"""

from __future__ import annotations

import numpy as np
import pytest

from prlp.config import LidarParams
from prlp.perception import lidar
from prlp.perception.train_classifier import SENSORS
from prlp.sim import lidar as lidar_sim

KERB = 0.15
ROAD_PEOPLE = [(6.0, -1.0), (11.0, 1.5), (16.0, -3.5), (21.0, 0.5)]
SIDEWALK_PEOPLE = [(4.5, 5.5), (9.0, 6.0), (14.0, 5.0), (19.0, 7.5)]


def _street(model: lidar_sim.LidarModel) -> np.ndarray:
    h = model.height_m
    people = [(x, y, 0.24, -h, 1.75 - h) for x, y in ROAD_PEOPLE]
    people += [(x, y, 0.24, KERB - h, KERB + 1.7 - h) for x, y in SIDEWALK_PEOPLE]
    poles = [(8.0, 4.2, 0.1, KERB - h, 4.0), (17.0, 4.3, 0.1, KERB - h, 4.0)]
    cylinders = np.array(people + poles)
    boxes = np.array(
        [
            [0.0, 9.0, 0.0, 120.0, 10.0, -h, KERB - h],  # sidewalk: kerb edge at y = 4 m
            [12.0, -5.0, 0.0, 4.5, 1.8, -h, 1.5 - h],  # parked car
        ]
    )
    inten = np.full(len(cylinders) + len(boxes), 0.4)
    pts, _, _ = lidar_sim.scan(
        model, *model.rays(), cylinders, boxes, inten, np.random.default_rng(3)
    )
    return pts


@pytest.mark.parametrize("sensor", list(SENSORS))
def test_people_on_the_road_and_beyond_a_kerb_are_found_by_every_sensor(sensor: str) -> None:
    model = SENSORS[sensor]
    pts = _street(model)
    tf = np.eye(4)
    tf[2, 3] = model.height_m
    scan = lidar.segment(pts, tf, LidarParams(), max_range=25.0)
    truth = np.array(ROAD_PEOPLE + SIDEWALK_PEOPLE)
    found = scan.candidates.xy
    assert len(found), sensor
    err = np.linalg.norm(truth[:, None] - found[None], axis=2).min(axis=1)
    assert (err < 0.3).all(), (sensor, err)
    assert len(found) == len(truth), (sensor, found)  # no kerb, pole or car
