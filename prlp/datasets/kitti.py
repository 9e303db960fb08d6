"""KITTI tracking → tracks table in the vehicle (IMU) frame.

Inputs, under one folder (the layout of KITTI's ``data_tracking_*`` archives):

* ``label/NNNN.txt``: ``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l X Y Z
  rotation_y``; ``X Y Z`` is the bottom centre of the 3-D box in the rectified reference camera
  frame (m). Only ``type == Pedestrian`` is kept.
* ``calib/NNNN.txt``: ``R_rect`` (3×3), ``Tr_velo_cam`` and ``Tr_imu_velo`` (3×4).
* ``oxts/NNNN.txt``: one OXTS record per frame; ego speed is ``vf`` (column 8), yaw rate ``wu``
  (column 22, rad/s, positive = turning left).

A camera point maps to the IMU frame (x forward, y left, z up) by the inverse of
``R_rect · Tr_velo_cam · Tr_imu_velo``. The IMU sits near the rear axle, so IMU coordinates are
used as the vehicle frame. Only pedestrians ahead of the vehicle (x > 0) and within
``params.kitti.max_range_m`` are kept.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from prlp.config import ImportParams
from prlp.datasets._files import read_numeric_rows, require_path
from prlp.errors import InputError, located
from prlp.schema import validate

KITTI_FPS = 10.0
"""Frame rate of KITTI tracking sequences (Hz)."""

OXTS_VF = 8
"""Column of the forward velocity ``vf`` (m/s) in an OXTS record."""

OXTS_WU = 22
"""Column of the yaw rate ``wu`` (rad/s, about the upward axis) in an OXTS record."""

LABEL_COLUMNS = 17


def parse_calibration(path: Path) -> dict[str, np.ndarray]:
    """Read a KITTI tracking calibration file into named arrays.

    Args:
        path: ``calib/NNNN.txt``; lines ``NAME[:] v1 v2 ...``.

    Returns:
        ``{name: flat float array}`` for every line.

    Raises:
        InputError: Missing/empty file or a non-numeric value.
    """
    require_path(path, "calibration file")
    out: dict[str, np.ndarray] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        try:
            out[parts[0].rstrip(":")] = np.array([float(v) for v in parts[1:]])
        except ValueError as exc:
            raise InputError(located(path, f"line {number}: non-numeric value ({exc})")) from exc
    if not out:
        raise InputError(located(path, "file is empty"))
    return out


def camera_to_vehicle(calib: dict[str, np.ndarray], path: Path | None = None) -> np.ndarray:
    """The 4×4 transform from rectified camera coordinates to the IMU/vehicle frame.

    Args:
        calib: Output of :func:`parse_calibration` (needs ``R_rect``, ``Tr_velo_cam``,
            ``Tr_imu_velo``).
        path: The calibration file, named in errors.

    Returns:
        ``inv(R_rect · Tr_velo_cam · Tr_imu_velo)`` as homogeneous 4×4 matrix.

    Raises:
        InputError: A matrix is missing or has the wrong number of values.
    """
    sizes = {"R_rect": 9, "Tr_velo_cam": 12, "Tr_imu_velo": 12}
    for name, size in sizes.items():
        if name not in calib:
            raise InputError(located(path, f"calibration has no {name}"))
        if calib[name].size != size:
            raise InputError(
                located(path, f"{name} has {calib[name].size} values, expected {size}")
            )
    r_rect = np.eye(4)
    r_rect[:3, :3] = calib["R_rect"].reshape(3, 3)
    velo_cam = np.eye(4)
    velo_cam[:3, :] = calib["Tr_velo_cam"].reshape(3, 4)
    imu_velo = np.eye(4)
    imu_velo[:3, :] = calib["Tr_imu_velo"].reshape(3, 4)
    return np.linalg.inv(r_rect @ velo_cam @ imu_velo)


def read_labels(path: Path) -> pd.DataFrame:
    """Read a KITTI tracking label file, keeping pedestrians.

    Args:
        path: ``label/NNNN.txt``.

    Returns:
        Columns ``frame, track_id, X, Y, Z`` (camera frame, m), one row per pedestrian box. May
        be empty when the sequence has no pedestrian.

    Raises:
        InputError: Missing/empty file, too few fields, or non-numeric coordinates.
    """
    require_path(path, "label file")
    if path.stat().st_size == 0:
        raise InputError(located(path, "file is empty"))
    try:
        raw = pd.read_csv(path, sep=r"\s+", header=None, engine="python")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(located(path, f"not a KITTI label file ({exc})")) from exc
    if raw.shape[1] < LABEL_COLUMNS:
        raise InputError(
            located(path, f"expected {LABEL_COLUMNS} fields per line, got {raw.shape[1]}")
        )
    short = raw.iloc[:, :LABEL_COLUMNS].isna().any(axis=1).to_numpy()
    if short.any():  # a line cut short (e.g. a truncated file) of any object type
        lines = ", ".join(str(i + 1) for i in np.flatnonzero(short)[:5])
        raise InputError(
            located(path, f"line(s) {lines}: fewer than {LABEL_COLUMNS} fields (cut short?)")
        )
    ped = raw[raw[2] == "Pedestrian"]
    out = pd.DataFrame(
        {
            "frame": pd.to_numeric(ped[0], errors="coerce"),
            "track_id": pd.to_numeric(ped[1], errors="coerce"),
            "X": pd.to_numeric(ped[13], errors="coerce"),
            "Y": pd.to_numeric(ped[14], errors="coerce"),
            "Z": pd.to_numeric(ped[15], errors="coerce"),
        }
    )
    bad = out.isna().any(axis=1).to_numpy()
    if bad.any():
        raise InputError(
            located(path, f"{int(bad.sum())} pedestrian line(s) with NaN or non-numeric values")
        )
    return out.astype({"frame": "int64", "track_id": "int64"}).reset_index(drop=True)


def load_sequence(root: Path, seq: str, params: ImportParams) -> pd.DataFrame:
    """Convert one KITTI sequence's pedestrians to the vehicle frame.

    Args:
        root: Folder holding ``label/``, ``calib/`` and ``oxts/``.
        seq: Sequence name (``"0013"``).
        params: Import parameters (``params.kitti.max_range_m``).

    Returns:
        Tracks rows (not yet validated); empty if no pedestrian is kept.
    """
    label_path = root / "label" / f"{seq}.txt"
    calib_path = root / "calib" / f"{seq}.txt"
    oxts_path = root / "oxts" / f"{seq}.txt"
    labels = read_labels(label_path)
    if labels.empty:
        return pd.DataFrame()
    transform = camera_to_vehicle(parse_calibration(calib_path), calib_path)
    oxts = read_numeric_rows(oxts_path, OXTS_WU + 1)
    last = int(labels["frame"].max())
    if last >= len(oxts):
        raise InputError(
            located(oxts_path, f"has {len(oxts)} records but {label_path.name} uses frame {last}")
        )
    cam = np.column_stack([labels[["X", "Y", "Z"]].to_numpy(), np.ones(len(labels))])
    veh = cam @ transform.T
    frames = labels["frame"].to_numpy()
    df = pd.DataFrame(
        {
            "dataset": "kitti",
            "scene": seq,
            "track_id": [f"kitti:{seq}:{tid}" for tid in labels["track_id"]],
            "frame": frames,
            "t": frames / KITTI_FPS,
            "x": veh[:, 0],
            "y": veh[:, 1],
            "ego_speed": oxts[frames, OXTS_VF],
            "ego_yaw_rate": oxts[frames, OXTS_WU],
            "source": f"{root.name}/label/{seq}.txt",
        }
    )
    keep = (df["x"] > 0) & (np.hypot(df["x"], df["y"]) <= params.kitti.max_range_m)
    return df[keep]


def load_kitti(src: Path, params: ImportParams) -> pd.DataFrame:
    """Read every labelled KITTI tracking sequence under ``src`` into one tracks table.

    Args:
        src: Folder with ``label/``, ``calib/`` and ``oxts/`` (e.g. ``kitti-tracking/``).
        params: The ``import`` section of params.yaml.

    Returns:
        The validated tracks table: ``dataset='kitti'``, ``scene`` = sequence, ``track_id`` =
        ``kitti:<seq>:<id>``, ``t`` = frame / 10 Hz, vehicle-frame ``x, y``, OXTS ``ego_speed``
        (vf) and ``ego_yaw_rate`` (wu), ``source`` = label file.

    Raises:
        InputError: Missing folders or files, malformed content, or no pedestrian at all.
    """
    src = Path(src)
    require_path(src, "KITTI folder")
    if not src.is_dir():
        raise InputError(located(src, "expected a KITTI tracking folder, got a file"))
    for sub in ("label", "calib", "oxts"):
        if not (src / sub).is_dir():
            raise InputError(located(src, f"no {sub}/ folder (expected label/, calib/, oxts/)"))
    sequences = sorted(p.stem for p in (src / "label").glob("*.txt"))
    if not sequences:
        raise InputError(located(src / "label", "no label files (*.txt)"))
    parts = [load_sequence(src, seq, params) for seq in sequences]
    parts = [p for p in parts if not p.empty]
    if not parts:
        raise InputError(located(src, "no pedestrian ahead of the vehicle in any sequence"))
    df = pd.concat(parts, ignore_index=True).sort_values(["track_id", "frame"], kind="stable")
    return validate(df, "tracks", src)
