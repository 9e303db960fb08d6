"""The sensors file: which topic plays which role, the base frame, fallback extrinsics.

A YAML file (see ``prlp/bags/sensors.example.yaml``) validated by pydantic; unknown keys are
errors. Every role is optional; perception needs at least a LiDAR or a camera, ego motion needs
odometry or GPS (+ IMU). With no sensors file, :func:`autodetect` picks topics by message type.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from prlp.errors import ConfigError, located

if TYPE_CHECKING:
    import numpy as np

ROLES = ("camera_image", "camera_info", "lidar", "odometry", "gps", "imu", "detections")


class Extrinsic(BaseModel):
    """Pose of a sensor frame in the base frame: translation plus roll/pitch/yaw or quaternion."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] | None = None
    quaternion: tuple[float, float, float, float] | None = None

    @model_validator(mode="after")
    def _one_rotation(self) -> Extrinsic:
        if self.rpy is not None and self.quaternion is not None:
            raise ValueError("give either rpy or quaternion, not both")
        return self

    def matrix(self) -> np.ndarray:
        """4×4 transform sensor frame → base frame."""
        from prlp.bags.decode import homogeneous, quaternion_matrix, rpy_matrix

        if self.quaternion is not None:
            rot = quaternion_matrix(*self.quaternion)
        else:
            rot = rpy_matrix(*(self.rpy or (0.0, 0.0, 0.0)))
        return homogeneous(rot, self.xyz)


class Sensors(BaseModel):
    """Role → topic map of a drive recording.

    Attributes:
        camera_image: ``sensor_msgs/Image`` or ``CompressedImage`` topic.
        camera_info: ``sensor_msgs/CameraInfo`` topic (needed with a camera image).
        lidar: ``sensor_msgs/PointCloud2`` topic.
        odometry: ``nav_msgs/Odometry`` topic (ego motion).
        gps: ``sensor_msgs/NavSatFix`` topic (ego motion when there is no odometry).
        imu: ``sensor_msgs/Imu`` topic (heading and yaw rate with GPS).
        detections: ``vision_msgs/Detection2DArray`` topic (recorded 2D detections).
        tf_static: Static transforms topic.
        base_frame: Vehicle frame (origin rear-axle midpoint, x forward, y left, z up).
        extrinsics: Sensor frame → pose in the base frame, used when ``/tf_static`` lacks it.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    camera_image: str | None = None
    camera_info: str | None = None
    lidar: str | None = None
    odometry: str | None = None
    gps: str | None = None
    imu: str | None = None
    detections: str | None = None
    tf_static: str = "/tf_static"
    base_frame: str = "base_link"
    extrinsics: dict[str, Extrinsic] = Field(default_factory=dict)

    def topics(self) -> dict[str, str]:
        """The configured roles and their topics (roles without a topic are left out)."""
        return {role: topic for role in ROLES if (topic := getattr(self, role)) is not None}


def load_sensors(path: str | Path) -> Sensors:
    """Read and validate a sensors file.

    Raises:
        ConfigError: Missing file, invalid YAML, unknown key or wrong type (the message names
            the file and the key).
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(located(path, "no such sensors file"))
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError as exc:
        raise ConfigError(located(path, "not a text (UTF-8) sensors file")) from exc
    except IsADirectoryError as exc:
        raise ConfigError(located(path, "is a directory, not a sensors file")) from exc
    except yaml.YAMLError as exc:
        raise ConfigError(located(path, f"not valid YAML ({exc})")) from exc
    if not isinstance(raw, dict):
        raise ConfigError(located(path, "expected a mapping of roles to topics"))
    try:
        return Sensors.model_validate(raw)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            key = ".".join(str(p) for p in err["loc"])
            if err["type"] == "extra_forbidden":
                problems.append(f"unknown key '{key}'")
            else:
                problems.append(f"key '{key}': {err['msg']}")
        raise ConfigError(located(path, "; ".join(problems))) from exc


def sensors_beside(bags: Iterable[str | Path], configured: str | Path) -> Path | None:
    """The sensors file of some bags: the one beside them, else the configured one.

    The CLI's rule (``prlp ingest``, ``prlp predict BAG``): the ``sensors.yaml`` in the bags'
    folder, else ``configured`` (``ingest.sensors``) when that file exists, else None (topics
    found by message type). A bag stored by the ingest flow in ``data/raw`` is so read with the
    file the flow read it with (the flow also applies ``data/raw/sensors.yaml`` to bags still in
    its landing zone, which it moves there).

    Args:
        bags: The bags read together with one sensors file.
        configured: ``ingest.sensors`` of the params.

    Returns:
        The sensors file, or None.

    Raises:
        ConfigError: The bags lie in folders with different ``sensors.yaml`` files, or some
            in a folder with one and some in a folder without: one sensors file cannot be
            right for both (give ``--sensors``).
    """
    folders = sorted({Path(b).absolute().parent for b in bags})
    beside = {folder: folder / "sensors.yaml" for folder in folders}
    found = [f for f in beside.values() if f.is_file()]
    if found and len(found) < len(folders):
        lacking = next(folder for folder, f in beside.items() if not f.is_file())
        raise ConfigError(
            located(
                found[0],
                f"is beside some bags but {lacking} has no sensors.yaml: one "
                "sensors file is read for all the bags, give --sensors",
            )
        )
    contents = {f.read_bytes() for f in found}
    if len(contents) > 1:
        raise ConfigError(
            located(
                found[0],
                f"differs from {found[1]}: the bags come from rigs with "
                "different sensors files, ingest them separately or give --sensors",
            )
        )
    if found:
        return found[0]
    return Path(configured) if Path(configured).is_file() else None


DERIVED_TOPIC = re.compile(
    r"ground|filter|obstacle|cluster|depth|downsampl|voxel|map|accumulat|aligned|segment", re.I
)
"""Topic names of derived streams (a ground-removed or filtered cloud, a depth camera's points
or images): the raw sensor topic beside them is preferred."""


def autodetect(topic_types: Mapping[str, str], base_frame: str = "base_link") -> Sensors:
    """Pick one topic per role by message type: a raw sensor stream first, then name order.

    For the LiDAR and the camera, a topic whose name says it is derived (:data:`DERIVED_TOPIC`:
    ``/points_ground``, ``/camera/depth/color/points``, ...) is taken only when there is no
    other; the sensors file names the topics when this guess is wrong.

    Args:
        topic_types: Topic → message type, as found in a bag.
        base_frame: Vehicle frame name.

    Returns:
        A sensors map (roles with no matching topic are None).
    """
    from prlp.bags.msgs import ROLE_TYPES

    chosen: dict[str, str] = {}
    for role in ROLES:
        matching = [t for t in topic_types if topic_types[t] in ROLE_TYPES[role]]
        if matching:
            ranked = role in ("lidar", "camera_image", "camera_info")
            chosen[role] = min(
                matching, key=lambda t: (ranked and bool(DERIVED_TOPIC.search(t)), t)
            )
    return Sensors(**chosen, base_frame=base_frame)


def dump_sensors(sensors: Sensors, path: str | Path, header: str = "") -> Path:
    """Write a sensors file (YAML) atomically, optionally preceded by a comment header."""
    from prlp.io import atomic_path

    data = sensors.model_dump(exclude_none=True)
    data["extrinsics"] = {
        k: {kk: list(vv) for kk, vv in v.items() if vv is not None}
        for k, v in data.get("extrinsics", {}).items()
    }
    if not data["extrinsics"]:
        del data["extrinsics"]
    text = "".join(f"# {line}\n" for line in header.splitlines() if header)
    text += yaml.safe_dump(data, sort_keys=False)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path
