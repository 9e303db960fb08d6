"""``params.yaml`` → validated, typed configuration.

Every section of ``params.yaml`` is a pydantic model that forbids unknown keys, so a typo or a
mistyped value is an error naming the key and the file. Stages read only their own section
(DVC stages declare exactly those keys in ``dvc.yaml``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, get_args

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from prlp.errors import ConfigError, located

DEFAULT_PARAMS = Path("params.yaml")


class UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader that refuses a mapping with the same key twice.

    Plain ``yaml.safe_load`` keeps the last value silently, so ``epochs: 20`` followed by a
    forgotten ``epochs: 2`` would train with 2.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """Build a mapping, raising on a duplicate key (with its line)."""
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _is_numeric(annotation: Any) -> bool:
    """Whether a field annotation is a number (``int``, ``float``, optionally ``| None``)."""
    if annotation in (int, float):
        return True
    args = [a for a in get_args(annotation) if a is not type(None)]
    return bool(args) and all(a in (int, float) for a in args)


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are validated strictly.

    YAML's ``true``/``false`` are not numbers here (pydantic would read ``epochs: true`` as 1).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_boolean_numbers(cls, value: Any, info: ValidationInfo) -> Any:
        field = cls.model_fields.get(info.field_name or "")
        if isinstance(value, bool) and field is not None and _is_numeric(field.annotation):
            raise ValueError("expects a number, not a boolean")
        return value


class VciImport(Section):
    """How VCI drone tracks are turned into ego-vehicle views (see :mod:`prlp.datasets.vci`).

    Every vehicle track whose median speed is at least ``min_ego_speed_mps`` is an ego vehicle
    in turn; pedestrians inside its frontal field of view for ``min_covisible_frames`` dataset
    frames become its tracks.
    """

    rear_axle_offset_m: float = Field(1.0, ge=0)
    fov_x_min_m: float = 0.0
    fov_x_max_m: float = Field(30.0, gt=0)
    fov_y_abs_m: float = Field(15.0, gt=0)
    min_ego_speed_mps: float = Field(0.5, ge=0)
    min_covisible_frames: int = Field(10, ge=1)


class KittiImport(Section):
    """KITTI tracking import options (see :mod:`prlp.datasets.kitti`)."""

    max_range_m: float = Field(50.0, gt=0)


class ImportParams(Section):
    """Dataset adapters (``prlp import``)."""

    kitti: KittiImport = KittiImport()
    vci: VciImport = VciImport()


class InteractionRule(Section):
    """Automatic replacement of the paper's manual removal of car-following scenes.

    The ego path is the strip ``x ≥ 0, |y| ≤ path_half_width_m``. A frame interacts when the
    pedestrian is within ``max_distance_m`` and, moving at its current relative velocity, is in
    the path or enters it within ``horizon_s``. A track is kept when at least ``min_frames`` of
    its frames interact (see :mod:`prlp.features.interaction`).
    """

    enabled: bool = True
    max_distance_m: float = Field(30.0, gt=0)
    path_half_width_m: float = Field(2.0, gt=0)
    horizon_s: float = Field(5.0, gt=0)
    min_frames: int = Field(2, ge=1)


class FeatureParams(Section):
    """Feature extraction (``prlp features``), paper section 2.1 (see prlp.features.pipeline)."""

    fps: float = Field(6.5, gt=0)
    max_gap_s: float = Field(1.0, gt=0)
    min_track_frames: int = Field(10, ge=2)
    lowess_window_s: float = Field(1.5, gt=0)
    lowess_iterations: int = Field(0, ge=0)
    causal_window_s: float = Field(1.0, gt=0)
    ttc_cap_s: float = Field(10.0, gt=0)
    interaction: InteractionRule = InteractionRule()


class TrajectoryParams(Section):
    """LSTM trajectory prediction (paper section 2.2) and its ADE study (section 3.2)."""

    t_pred: int = Field(5, ge=1)
    t_pred_study: list[int] = [1, 2, 3, 4, 5, 6, 7, 8]
    min_obs: int = Field(4, ge=2)
    max_obs: int = Field(12, ge=2)
    hidden_size: int = Field(32, ge=1)
    num_layers: int = Field(1, ge=1)
    target: Literal["absolute", "offset", "residual_cv"] = "residual_cv"
    extra_inputs: bool = False
    absolute_position: bool = False
    ensemble: int = Field(1, ge=1)
    mirror: bool = False
    validation_share: float = Field(0.0, ge=0, lt=1)
    frame: Literal["vehicle", "ego", "auto"] = "vehicle"
    epochs: int = Field(20, ge=1)
    min_steps: int = Field(1500, ge=0)
    batch_size: int = Field(128, ge=1)
    learning_rate: float = Field(3e-3, gt=0)
    weight_decay: float = Field(0.0, ge=0)
    folds: int = Field(5, ge=2)
    repeats: int = Field(3, ge=1)
    study_mode: Literal["slice", "per_horizon"] = "slice"
    group_by: Literal["scene", "track"] = "scene"
    threads: int = Field(1, ge=1)
    min_windows: int = Field(32, ge=1)

    @model_validator(mode="after")
    def _windows(self) -> TrajectoryParams:
        if self.min_obs > self.max_obs:
            raise ValueError(f"min_obs ({self.min_obs}) must not exceed max_obs ({self.max_obs})")
        if not self.t_pred_study or min(self.t_pred_study) < 1:
            raise ValueError("t_pred_study must list horizons >= 1")
        return self


class ClusteringParams(Section):
    """Risk-level discovery (paper section 2.3); rule documented in ``prlp.risk.selection``."""

    features: list[str] = ["x", "y", "vx", "vy", "ttc"]
    mirror_symmetric: bool = False
    """Cluster and classify the mirror-canonical state (``prlp.risk.symmetry``); paper: false."""
    k: int | None = Field(4, ge=2)
    k_min: int = Field(2, ge=2)
    k_max: int = Field(8, ge=2)
    method: Literal["auto", "kpca_kmc", "sc", "tiered"] = "auto"
    kpca_gamma: float | None = None
    kpca_components: int = Field(5, ge=1)
    sc_neighbors: int = Field(10, ge=2)
    exact_max_states: int = Field(4000, ge=100)
    nystrom_components: int = Field(300, ge=10)
    silhouette_sample: int = Field(2000, ge=100)
    min_cluster_share: float = Field(0.02, ge=0, lt=0.5)
    stability_resamples: int = Field(10, ge=0)

    @model_validator(mode="after")
    def _k_range(self) -> ClusteringParams:
        if self.k_min > self.k_max:
            raise ValueError(f"k_min ({self.k_min}) must not exceed k_max ({self.k_max})")
        return self


class ClassifierParams(Section):
    """Kernel SVM risk-level classifiers (paper Tables II/III)."""

    kernels: list[Literal["linear", "quadratic", "cubic", "gaussian"]] = [
        "linear",
        "quadratic",
        "cubic",
        "gaussian",
    ]
    c: float = Field(10.0, gt=0)
    folds: int = Field(5, ge=2)
    max_train_states: int = Field(20000, ge=100)
    speed_rows: int = Field(100000, ge=1000)
    accuracy_tolerance: float = Field(0.005, ge=0, le=1)


class NamingParams(Section):
    """Absolute guards of the level-naming rule (documented in ``prlp.risk.naming``).

    Centroid quantities: mean TTC (s), range ``hypot(x, y)`` (m), closing speed ``-v·p/|p|``
    (m/s), longitudinal speed ``|vx|`` (m/s).
    """

    ttc_low_s: float = Field(6.0, gt=0)
    ttc_high_s: float = Field(6.0, gt=0)
    near_m: float = Field(15.0, gt=0)
    fast_closing_mps: float = Field(3.0, gt=0)
    slow_longitudinal_mps: float = Field(2.0, gt=0)

    @model_validator(mode="after")
    def _ttc_order(self) -> NamingParams:
        if self.ttc_low_s > self.ttc_high_s:
            raise ValueError(
                f"ttc_low_s ({self.ttc_low_s}) must not exceed ttc_high_s ({self.ttc_high_s})"
            )
        return self


class OperatingPointParams(Section):
    """Warning operating point of Φ_all (documented in ``prlp.risk.operating_point``)."""

    enabled: bool = True
    max_dangerous_miss: float = Field(0.04, gt=0, le=1)
    max_alert_miss: float = Field(0.12, gt=0, le=1)
    max_accuracy_cost: float = Field(0.03, ge=0, le=1)
    max_false_warning: float = Field(0.12, gt=0, le=1)


REFERENCE_DIR = "data/reference"
"""Where ``risk.reference`` may point, relative to the project (git-tracked).

The ``cluster`` stage of ``dvc.yaml`` lists this folder as a dependency, so a changed reference
level definition makes the stage stale and ``dvc repro`` re-runs it (and, through its outputs,
the stages after it): the file's content counts, not only the params key naming it.
"""


class RiskParams(Section):
    """Risk identification: clustering, classifiers, end-to-end evaluation."""

    clustering: ClusteringParams = ClusteringParams()
    classifier: ClassifierParams = ClassifierParams()
    operating_point: OperatingPointParams = OperatingPointParams()
    naming: NamingParams = NamingParams()
    folds: int = Field(5, ge=2)
    repeats: int = Field(3, ge=1)
    group_by: Literal["scene", "track"] = "scene"
    trajectory: Literal["served", "lstm", "cv"] = "served"
    bootstrap: int = Field(200, ge=10)
    min_states_per_cluster: int = Field(5, ge=1)
    reference: str | None = None

    @field_validator("reference")
    @classmethod
    def _reference(cls, value: str | None) -> str | None:
        if value is None:
            return value
        path = Path(value)
        inside = not path.is_absolute() and ".." not in path.parts
        if not inside or path.parts[:2] != Path(REFERENCE_DIR).parts or len(path.parts) < 3:
            raise ValueError(
                f"must be a file under {REFERENCE_DIR}/ (got {value}): the cluster stage of "
                f"dvc.yaml depends on that folder, so a reference elsewhere could change "
                f"without `dvc repro` noticing (`prlp risk cluster --reference` reads any file)"
            )
        return value


class GateParams(Section):
    """Promotion gate from challenger to champion."""

    max_dangerous_error: float = Field(0.05, ge=0, le=1)
    max_alert_error: float = Field(0.15, ge=0, le=1)
    max_false_warning: float = Field(0.15, ge=0, le=1)
    min_level_states: int = Field(60, ge=0)
    error_tolerance: float = Field(0.005, ge=0, le=1)
    max_accuracy_drop: float = Field(0.01, ge=0, le=1)
    min_accuracy: float = Field(0.5, ge=0, le=1)


class LidarParams(Section):
    """LiDAR pedestrian detection (:mod:`prlp.perception.lidar`)."""

    min_range_m: float = Field(1.0, ge=0)
    ground_cell_m: float = Field(1.0, gt=0)
    ground_max_step_m: float = Field(0.3, gt=0)
    ground_plane_tolerance_m: float = Field(0.5, gt=0)
    min_height_m: float = Field(0.2, ge=0)
    max_height_m: float = Field(3.0, gt=0)
    cluster_cell_m: float = Field(0.15, gt=0)
    cluster_spacings: float = Field(1.5, gt=0)
    cluster_ref_range_m: float = Field(20.0, gt=0)
    ped_min_height_m: float = Field(1.0, gt=0)
    ped_max_height_m: float = Field(2.1, gt=0)
    ped_max_cut_top_m: float = Field(1.95, gt=0)
    ped_max_bottom_m: float = Field(0.8, gt=0)
    ped_min_vertical_extent_m: float = Field(0.5, ge=0)
    ped_min_width_m: float = Field(0.25, ge=0)
    ped_max_width_m: float = Field(0.9, gt=0)
    ped_max_depth_std_m: float = Field(0.2, gt=0)
    ped_min_thickness_m: float = Field(0.03, ge=0)
    ped_flat_test_width_m: float = Field(0.45, ge=0)
    ped_max_footprint_m: float = Field(1.2, gt=0)
    min_points_at_10m: float = Field(20.0, ge=0)
    decision: Literal["model", "rules"] = "model"
    classifier: str | None = None
    partial_threshold: float = Field(0.15, ge=0, le=1)
    min_cluster_points: int = Field(4, ge=3)
    split_width_m: float = Field(0.8, ge=0)
    split_max_footprint_m: float = Field(1.6, gt=0)
    split_person_m: float = Field(0.55, gt=0)
    split_dip_m: float = Field(0.2, ge=0)
    surface_correction: bool = True
    body_radius_m: tuple[float, float] = (0.1, 0.35)
    body_depth_ratio: float = Field(0.65, gt=0)


class CameraParams(Section):
    """2D detection and camera geometry (:mod:`prlp.perception.detect2d`, ``fusion``)."""

    min_score: float = Field(0.3, ge=0)
    nms_iou: float = Field(0.5, gt=0, le=1)
    hog_scale: float = Field(1.05, gt=1)
    hog_min_image_height: int = Field(720, ge=128)
    hog_stride: int = Field(8, ge=1)
    hog_hit_threshold: float = 0.0
    onnx_input_size: int = Field(640, ge=32)
    onnx_person_class: int = Field(0, ge=0)
    ground_z_m: float = 0.0
    min_box_points: int = Field(3, ge=1)
    confirm_above: float = Field(0.9, ge=0)


class TrackerParams(Section):
    """Multi-pedestrian tracker (:mod:`prlp.perception.tracking`)."""

    gate_m: float = Field(1.5, gt=0)
    min_hits: int = Field(3, ge=1)
    max_misses: int = Field(5, ge=0)
    process_noise: float = Field(1.0, gt=0)
    measurement_noise_m: float = Field(0.1, gt=0)
    initial_speed_sigma: float = Field(2.0, gt=0)
    fill_gaps: bool = True
    weak_gate_m: float = Field(1.0, ge=0)


class IngestParams(Section):
    """Bag ingest and perception."""

    sensors: str = "data/sensors.yaml"
    detector: Literal["auto", "lidar", "hog", "onnx", "topic", "fusion"] = "auto"
    onnx_model: str | None = None
    max_range_m: float = Field(25.0, gt=0)
    sync_tolerance_s: float = Field(0.05, gt=0)
    ego_max_gap_s: float = Field(0.5, ge=0)
    max_coordinate_m: float = Field(1000.0, gt=0)
    lock_timeout_s: float = Field(600.0, gt=0)
    lidar: LidarParams = LidarParams()
    camera: CameraParams = CameraParams()
    tracker: TrackerParams = TrackerParams()


TRACKS_STORE = "data/interim"
"""The ingest's partition store (``tracks/``, ``manifest.parquet``), relative to the project.

The pipeline's ``bags`` source reads it there (``prlp.pipeline.sources.PARTITIONS``), so
``orchestration.store`` may only name it (a store elsewhere would be ingested, never trained on).
"""


class OrchestrationParams(Section):
    """Prefect flows: task runner, data layout of the ingest flow, schedule, retries."""

    task_runner: Literal["threads", "dask", "ray", "sequential"] = "threads"
    max_workers: int = Field(2, ge=1)
    dask_address: str | None = None
    dask_processes: bool = True
    ray_address: str | None = None
    landing: str = "data/landing"
    raw: str = "data/raw"
    quarantine: str = "data/quarantine"
    store: str = TRACKS_STORE
    dvc_add: bool = True
    dvc_push: bool = True
    dvc_remote: str | None = ".prlp/dvc-remote"
    git_commit: bool = False
    cron: str = "0 2 * * *"
    timezone: str = "UTC"
    work_pool: str = "prlp-process"
    retrain_limit: str = "prlp-retrain"
    register_dataset: str | None = None
    lock_timeout_s: float = Field(3600.0, gt=0)
    retries: int = Field(2, ge=0)
    retry_delay_s: float = Field(2.0, ge=0)

    @field_validator("store")
    @classmethod
    def _store(cls, value: str) -> str:
        if Path(value) != Path(TRACKS_STORE):
            raise ValueError(
                f"must be {TRACKS_STORE}: the pipeline's bags source reads the partitions there "
                f"(dvc.yaml, prlp.pipeline.sources), so {value} would never be trained on"
            )
        return value


class MlflowParams(Section):
    """MLflow tracking and registry."""

    experiment: str = "prlp"
    tracking_uri: str | None = None
    retries: int = Field(3, ge=0)
    backoff_s: float = Field(1.0, ge=0)
    lock_timeout_s: float = Field(120.0, gt=0)
    lock_ttl_s: float = Field(300.0, gt=0)
    request_timeout_s: float = Field(10.0, gt=0)
    probe_timeout_s: float = Field(5.0, gt=0)


class Params(Section):
    """The whole ``params.yaml``."""

    seed: int = 42
    datasets: list[str] = ["kitti", "vci-dut"]
    import_: ImportParams = Field(ImportParams(), alias="import")
    features: FeatureParams = FeatureParams()
    trajectory: TrajectoryParams = TrajectoryParams()
    risk: RiskParams = RiskParams()
    gate: GateParams = GateParams()
    ingest: IngestParams = IngestParams()
    orchestration: OrchestrationParams = OrchestrationParams()
    mlflow: MlflowParams = MlflowParams()

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


def load_params(
    path: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    missing_ok: bool = False,
) -> Params:
    """Load and validate ``params.yaml``.

    Args:
        path: The params file. Defaults to ``./params.yaml``; if that does not exist, the
            embedded defaults are used.
        overrides: Dotted-key overrides applied on top of the file (``{"trajectory.epochs": 2}``).
        missing_ok: Use the embedded defaults when an explicit ``path`` does not exist.

    Returns:
        The validated parameters.

    Raises:
        ConfigError: The file is unreadable or a key is unknown or has a wrong type. The message
            names the file and the dotted key.
    """
    explicit = path is not None
    path = Path(path) if path is not None else DEFAULT_PARAMS
    raw: dict[str, Any] = {}
    if path.exists():
        try:
            raw = yaml.load(path.read_text(encoding="utf-8"), Loader=UniqueKeyLoader) or {}
        except UnicodeDecodeError as exc:
            raise ConfigError(located(path, "not a text (UTF-8) params file")) from exc
        except IsADirectoryError as exc:
            raise ConfigError(located(path, "is a directory, not a params file")) from exc
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ConfigError(located(path, f"not valid YAML{where}: {problem}")) from exc
        if not isinstance(raw, dict):
            raise ConfigError(located(path, "expected a mapping of sections at the top level"))
    elif explicit and not missing_ok:
        raise ConfigError(located(path, "no such params file"))
    for dotted, value in (overrides or {}).items():
        set_dotted(raw, dotted, value)
    try:
        return Params.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(located(path, _describe(exc))) from exc


def set_dotted(raw: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in a nested params mapping (the one dotted-override setter).

    :func:`load_params` applies its ``overrides`` with it; tools that write a params file with
    overrides (the demo workspace, the DVC test harness) use it too.
    """
    node = raw
    *parents, leaf = dotted.split(".")
    for key in parents:
        node = node.setdefault(key, {})
    node[leaf] = value


def _describe(exc: ValidationError) -> str:
    """One line per problem: ``unknown key 'a.b'`` or ``a.b: <reason> (got <value>)``."""
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"]).replace("import_", "import")
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            lines.append(f"unknown key '{key}'")
        else:
            lines.append(f"key '{key}': {msg} (got {err.get('input')!r})")
    return "; ".join(lines)


def flatten(params: Params) -> dict[str, Any]:
    """Flatten params to dotted keys (for MLflow params and logging)."""
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, sub in value.items():
                walk(f"{prefix}.{key}" if prefix else key, sub)
        else:
            out[prefix] = value

    walk("", params.model_dump(by_alias=True))
    return out
