"""VCI-DUT / VCI-CITR drone tracks → tracks table seen from each vehicle in turn.

The drone records pedestrians and vehicles in one top-view frame (metres) whose **+y points
down** (image-derived, left-handed). Every vehicle track that actually drives (median speed of at
least ``min_ego_speed_mps``) serves in turn as the ego vehicle; the pedestrians co-visible with it
are converted into its frame with the rule of the data README: with the tracked centre ``p_c``,
heading ``psi`` and the rear axle ``rear_axle_offset_m`` behind ``p_c`` along the heading,
``d = p_ped − p_rear``::

    x_fwd  = d.x·cos(psi) + d.y·sin(psi)
    y_left = d.x·sin(psi) − d.y·cos(psi)

Only pedestrians inside a frontal field of view (``fov_x_min_m ≤ x ≤ fov_x_max_m``,
``|y| ≤ fov_y_abs_m``) are kept, mimicking on-board sensors, and only if they are in it for at
least ``min_covisible_frames`` dataset frames.

A **scene** is one clip seen from one ego vehicle (``<clip>/veh<id>``), so a pedestrian seen by
two vehicles gives two tracks, ``<dataset>:<clip>:v<veh>:p<ped>``. ``t`` counts seconds from the
ego vehicle's first frame. ``ego_speed`` is the EKF speed ``vel_est``; ``ego_yaw_rate`` is
``−d(psi)/dt`` by backward differences (rad/s, positive = turning left, as in a right-handed
vehicle frame; a frame's rate uses no later frame, :func:`prlp.timeseries.past_rate`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from prlp.config import ImportParams, VciImport
from prlp.datasets._files import read_csv_table, require_path
from prlp.errors import InputError, located
from prlp.schema import validate
from prlp.timeseries import past_rate

VCI_FPS: dict[str, float] = {"vci-dut": 23.976, "vci-citr": 29.97}
"""Video frame rate of each VCI dataset (Hz)."""

PED_COLUMNS = ("id", "frame", "x_est", "y_est", "vx_est", "vy_est")
VEH_COLUMNS = ("id", "frame", "x_est", "y_est", "psi_est", "vel_est")
VEH_SUFFIX = "_traj_veh_filtered.csv"
PED_SUFFIX = "_traj_ped_filtered.csv"
_DUT_CLIP = re.compile(r"^(intersection|roundabout)_\d+$")
_CITR_CLIP = re.compile(r"(interaction|normal_driving|yeild|yield|no_vehicle)")


@dataclass(frozen=True)
class Clip:
    """One recorded clip: its name and its vehicle and pedestrian files."""

    name: str
    vehicles: Path
    pedestrians: Path


def to_vehicle_frame(
    px: np.ndarray,
    py: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    psi: np.ndarray,
    rear_axle_offset_m: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Convert drone-frame pedestrian positions into a vehicle frame (x forward, y left).

    Args:
        px: Pedestrian x in the drone frame (m).
        py: Pedestrian y in the drone frame (m, +y down).
        cx: Vehicle tracked-centre x (m).
        cy: Vehicle tracked-centre y (m).
        psi: Vehicle heading in the drone frame (rad).
        rear_axle_offset_m: Rear axle behind the centre along the heading (m).

    Returns:
        ``(x_fwd, y_left)`` relative to the rear-axle midpoint (m); arrays broadcast.
    """
    cos, sin = np.cos(psi), np.sin(psi)
    dx = px - (cx - rear_axle_offset_m * cos)
    dy = py - (cy - rear_axle_offset_m * sin)
    return dx * cos + dy * sin, dx * sin - dy * cos


def detect_dataset(src: Path, clips: list[Clip]) -> str:
    """Tell VCI-DUT from VCI-CITR by clip names, else by folder names.

    DUT clips are ``intersection_NN`` / ``roundabout_NN``; CITR clips are named after their
    experiment (``front_interaction``, ``bidirection_normal_driving``, ``unidirection_yeild``...).
    Failing that, a folder named with a ``dut`` or ``citr`` token decides.

    Args:
        src: The folder or file given on the command line.
        clips: The clips found under it.

    Returns:
        ``"vci-dut"`` or ``"vci-citr"``.

    Raises:
        InputError: Neither the clip names nor the folder names say which dataset this is.
    """
    names = [c.name.split("/")[-1] for c in clips]
    if names and all(_DUT_CLIP.match(n) for n in names):
        return "vci-dut"
    if names and all(_CITR_CLIP.search(n) for n in names):
        return "vci-citr"
    for part in reversed(src.resolve().parts):
        tokens = set(re.split(r"[-_. ]", part.lower()))
        if "citr" in tokens:
            return "vci-citr"
        if "dut" in tokens:
            return "vci-dut"
    raise InputError(located(src, "cannot tell VCI-DUT from VCI-CITR: pass --dataset"))


def find_clips(src: Path) -> list[Clip]:
    """Clips under ``src`` (a folder searched recursively, or one vehicle/pedestrian CSV).

    A clip needs both ``<clip>_traj_veh_filtered.csv`` and ``<clip>_traj_ped_filtered.csv``;
    clips without vehicles (pedestrian-only experiments) or without pedestrians are skipped.

    Args:
        src: Folder or CSV file.

    Returns:
        The clips, sorted by name. Names include sub-folders relative to ``src``.

    Raises:
        InputError: ``src`` is missing, or no complete clip is found.
    """
    require_path(src, "VCI folder or file")
    if src.is_file():
        stem = src.name.replace(VEH_SUFFIX, "").replace(PED_SUFFIX, "")
        if stem == src.name:
            raise InputError(located(src, f"expected a *{VEH_SUFFIX} or *{PED_SUFFIX} file"))
        veh, ped = src.with_name(stem + VEH_SUFFIX), src.with_name(stem + PED_SUFFIX)
        for path in (veh, ped):
            require_path(path, "file (a VCI clip needs both vehicle and pedestrian files)")
        return [Clip(stem, veh, ped)]
    clips = []
    for veh in sorted(src.rglob("*" + VEH_SUFFIX)):
        ped = veh.with_name(veh.name.replace(VEH_SUFFIX, PED_SUFFIX))
        if ped.exists():
            rel = veh.relative_to(src).as_posix().replace(VEH_SUFFIX, "")
            clips.append(Clip(rel, veh, ped))
    if not clips:
        raise InputError(
            located(src, f"no VCI clip (pairs of *{VEH_SUFFIX} and *{PED_SUFFIX} files)")
        )
    return clips


def ego_motion(veh: pd.DataFrame, fps: float) -> pd.DataFrame:
    """Add ``t`` (s from the vehicle's first frame) and ``yaw_rate`` (rad/s, left positive).

    Args:
        veh: One vehicle's rows (``frame``, ``psi_est``), any order.
        fps: Frame rate (Hz).

    Returns:
        The rows sorted by frame with ``t`` and ``yaw_rate`` columns.
    """
    veh = veh.sort_values("frame").copy()
    t = (veh["frame"].to_numpy() - veh["frame"].iloc[0]) / fps
    veh["t"] = t
    if len(veh) >= 2:
        # The drone frame is left-handed: a growing psi turns right in the vehicle frame.
        veh["yaw_rate"] = -past_rate(np.unwrap(veh["psi_est"].to_numpy()), t)
    else:
        veh["yaw_rate"] = np.nan
    return veh


def load_clip(clip: Clip, dataset: str, params: VciImport, root: Path) -> pd.DataFrame:
    """Pedestrians of one clip as seen from each of its driving vehicles.

    Args:
        clip: The clip's files.
        dataset: ``"vci-dut"`` or ``"vci-citr"``.
        params: VCI import parameters.
        root: Folder the ``source`` column is relative to.

    Returns:
        Tracks rows (not yet validated), possibly empty.
    """
    fps = VCI_FPS[dataset]
    veh = read_csv_table(clip.vehicles, VEH_COLUMNS, finite=VEH_COLUMNS)
    ped = read_csv_table(clip.pedestrians, PED_COLUMNS, finite=PED_COLUMNS)
    egos = [
        ego_motion(g, fps)
        for _, g in veh.groupby("id", sort=True)
        if g["vel_est"].median() >= params.min_ego_speed_mps
    ]
    if not egos:
        return pd.DataFrame()
    ego = pd.concat(egos, ignore_index=True)
    pairs = ped.merge(ego, on="frame", suffixes=("_p", "_v"))
    x, y = to_vehicle_frame(
        pairs["x_est_p"].to_numpy(),
        pairs["y_est_p"].to_numpy(),
        pairs["x_est_v"].to_numpy(),
        pairs["y_est_v"].to_numpy(),
        pairs["psi_est"].to_numpy(),
        params.rear_axle_offset_m,
    )
    inside = (
        (x >= params.fov_x_min_m) & (x <= params.fov_x_max_m) & (np.abs(y) <= params.fov_y_abs_m)
    )
    pairs = pairs.assign(x=x, y=y)[inside]
    counts = pairs.groupby(["id_v", "id_p"])["frame"].transform("size")
    pairs = pairs[counts >= params.min_covisible_frames]
    if pairs.empty:
        return pd.DataFrame()
    vid = pairs["id_v"].astype("int64").astype(str)
    pid = pairs["id_p"].astype("int64").astype(str)
    return pd.DataFrame(
        {
            "dataset": dataset,
            "scene": clip.name + "/veh" + vid,
            "track_id": f"{dataset}:{clip.name}:v" + vid + ":p" + pid,
            "frame": pairs["frame"].astype("int64"),
            "t": pairs["t"],
            "x": pairs["x"],
            "y": pairs["y"],
            "ego_speed": pairs["vel_est"],
            "ego_yaw_rate": pairs["yaw_rate"],
            "source": clip.pedestrians.relative_to(root).as_posix(),
        }
    )


def load_vci(src: Path, params: ImportParams, dataset: str | None = None) -> pd.DataFrame:
    """Read VCI-DUT or VCI-CITR clips under ``src`` into one tracks table.

    Args:
        src: A dataset folder (searched recursively) or one clip's vehicle/pedestrian CSV.
        params: The ``import`` section of params.yaml (``params.vci``).
        dataset: ``"vci-dut"`` or ``"vci-citr"``; None detects it from folder or clip names.

    Returns:
        The validated tracks table (see the module docstring for the columns' meaning).

    Raises:
        InputError: Missing/malformed files, unknown dataset, or no pedestrian in any view.
    """
    src = Path(src)
    clips = find_clips(src)
    if dataset is None:
        dataset = detect_dataset(src, clips)
    if dataset not in VCI_FPS:
        raise InputError(
            located(src, f"unknown VCI dataset {dataset!r}; expected one of {sorted(VCI_FPS)}")
        )
    root = src if src.is_dir() else src.parent
    parts = [load_clip(clip, dataset, params.vci, root) for clip in clips]
    parts = [p for p in parts if not p.empty]
    if not parts:
        raise InputError(located(src, "no pedestrian in the field of view of any vehicle"))
    df = pd.concat(parts, ignore_index=True).sort_values(["track_id", "frame"], kind="stable")
    return validate(df, "tracks", src)
