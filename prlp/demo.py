"""``prlp demo``: the whole platform end to end, on one machine, with embedded defaults.

:func:`run_demo` builds a throw-away project workspace (``.prlp/demo`` by default): a git
repository with ``dvc init``, the repository's ``dvc.yaml`` and ``params.yaml`` (overridden with
:data:`DEMO_PARAMS` so that it finishes in minutes on two cores) and a DVC remote in a local
folder. It then

1. synthesises a few drive bags (``prlp.sim.write_drive``: mixed scenarios, straight and right
   turn, ROS 1 / ROS 2 sqlite3 / mcap, plus one truncated upload that must be quarantined)
   into ``data/landing/`` — or, with ``--data kitti|vci PATH``, points the pipeline at a public
   dataset folder instead;
2. runs the nightly Prefect flow (:func:`flows.nightly.nightly`) on Prefect's ephemeral API
   (``PREFECT_HOME`` inside the workspace): ingest → ``dvc add``/``push`` → ``dvc repro`` →
   MLflow run (``sqlite:///`` store in the workspace) → registered models → promotion gate;
3. writes the data summary (Table I, Fig. 6), builds the self-contained HTML report and logs it
   to the MLflow run;
4. runs ``prlp predict --model models:/prlp-risk@champion`` on one of the bags (risk table and
   one risk-timeline figure per pedestrian);
5. prints a summary with the commands that open the MLflow and Prefect UIs on the stores.

Progress is one line per stage (rich). Everything lives in the workspace, which is recreated on
every run (only a folder carrying the demo's marker file is ever deleted).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prlp.errors import ConfigError, InputError, PRLPError, located
from prlp.paths import REPO_ROOT

MARKER = ".prlp-demo"
"""File that marks a folder as a demo workspace (the only kind :func:`run_demo` deletes)."""

PROJECT_FILES: tuple[str, ...] = (
    "dvc.yaml",
    "params.yaml",
    ".dvcignore",
    ".gitignore",
    ".dvc/plots/ade.json",
    "data/.gitignore",
    "data/README.md",
    "data/sensors.yaml",
)
"""Repository files the workspace's pipeline needs (missing optional ones are skipped)."""

DEMO_PARAMS: dict[str, Any] = {
    "trajectory.epochs": 6,
    "trajectory.min_steps": 250,
    "trajectory.folds": 3,
    "trajectory.hidden_size": 24,
    "risk.folds": 3,
    "risk.clustering.k_max": 6,
    "risk.clustering.exact_max_states": 2000,
    "risk.clustering.silhouette_sample": 1000,
    "risk.clustering.nystrom_components": 150,
    "risk.classifier.folds": 3,
    "risk.classifier.max_train_states": 3000,
    "risk.classifier.speed_rows": 5000,
    "orchestration.git_commit": True,
    "orchestration.retry_delay_s": 0.5,
}
"""Params overrides of the demo: the paper's method, smaller studies (minutes on two cores)."""

SYNTHETIC_GATE: dict[str, Any] = {"gate.max_dangerous_error": 0.5, "gate.max_alert_error": 0.5}
"""Gate of the synthetic-drive demo only (public datasets keep params.yaml's gate).

A few short synthetic drives give a handful of interacting pedestrians, on which the production
gate (Dangerous < 5 %, Alert < 15 % missed) is out of reach; the demo loosens it so that the
whole champion path (alias, ``prlp predict models:/prlp-risk@champion``) runs. The summary
prints the thresholds used; ``--set gate.max_dangerous_error=0.05`` restores the production one.
"""

DRIVES: tuple[tuple[str, str, str], ...] = (
    ("crossing", "straight", "ros1"),
    ("yielding", "right_turn", "sqlite3"),
    ("crossing", "right_turn", "mcap"),
    ("mixed", "straight", "ros1"),
    ("walking_along", "straight", "sqlite3"),
    ("yielding", "straight", "mcap"),
)
"""Scenario, manoeuvre and bag format of the synthetic drives, in order (cycled)."""

PUBLIC: dict[str, str] = {"kitti": "kitti", "vci": "vci-dut", "vci-dut": "vci-dut"}
PUBLIC["vci-citr"] = "vci-citr"
"""``--data`` word → pipeline dataset name (``vci`` is VCI-DUT; ``vci-citr`` the CITR part)."""


@dataclass
class DemoSummary:
    """What the demo did and measured (also printed by :func:`print_summary`).

    Attributes:
        workspace: The demo project folder.
        dataset: The pipeline dataset (``bags``, ``kitti``, ``vci-dut``, ``vci-citr``).
        wall_s: Wall time of the whole demo (s).
        stages: Wall time of every stage (s), in order.
        ingested: Bags ingested.
        quarantined: Quarantined bag name → error.
        pedestrians: Pedestrian tracks in the imported tracks table.
        interacting: Tracks kept by the features stage (interacting with the ego vehicle).
        states: Feature states (6.5 fps) the models learned from.
        t_pred: Prediction horizon of the production model (frames).
        ade_lstm: ADE of the LSTM at ``t_pred`` (m).
        ade_cv: ADE of the constant-velocity baseline at ``t_pred`` (m).
        accuracy: End-to-end accuracy of the predicted risk levels.
        errors: Miss rate per level (share of the level's true states predicted as another).
        promoted: The gate's decision.
        reason: The gate's reason.
        version: The new ``prlp-risk`` version.
        champion: The ``prlp-risk`` version holding the ``champion`` alias after the run.
        run_id: MLflow run of the retrain.
        tracking_uri: The MLflow store.
        prefect_home: The Prefect home of the ephemeral API.
        report: The HTML report.
        predicted: The input ``prlp predict`` ran on.
        risk_table: Its risk table.
        figures: Its risk-timeline figures.
        predict_model: The model URI ``prlp predict`` used.
    """

    workspace: Path
    dataset: str
    wall_s: float = 0.0
    stages: dict[str, float] = field(default_factory=dict)
    ingested: list[str] = field(default_factory=list)
    quarantined: dict[str, str] = field(default_factory=dict)
    pedestrians: int = 0
    interacting: int = 0
    states: int = 0
    t_pred: int = 5
    ade_lstm: float = float("nan")
    ade_cv: float = float("nan")
    accuracy: float = float("nan")
    errors: dict[str, float] = field(default_factory=dict)
    promoted: bool = False
    reason: str = ""
    version: str | None = None
    champion: str | None = None
    run_id: str = ""
    tracking_uri: str = ""
    prefect_home: Path | None = None
    report: Path | None = None
    predicted: Path | None = None
    risk_table: Path | None = None
    figures: list[Path] = field(default_factory=list)
    predict_model: str = ""
    gate: dict[str, float] = field(default_factory=dict)

    @property
    def mlflow_ui(self) -> str:
        """The command that opens the MLflow UI on the demo's store."""
        return f"{_bin('mlflow')} ui --backend-store-uri {self.tracking_uri} --host 127.0.0.1"

    @property
    def prefect_ui(self) -> str:
        """The command that opens the Prefect UI on the demo's (ephemeral API) database."""
        return f"PREFECT_HOME={self.prefect_home} {_bin('prefect')} server start --host 127.0.0.1"


def _bin(name: str) -> str:
    """The venv's console script ``name`` (absolute), else the bare name."""
    path = Path(sys.executable).parent / name
    return str(path) if path.exists() else name


# --------------------------------------------------------------------------- workspace


def prepare_workspace(workdir: Path, overrides: Mapping[str, Any]) -> Path:
    """(Re)create the demo project: pipeline files, code, git repo, ``dvc init``, local remote.

    Args:
        workdir: Folder of the workspace; an existing one must be an earlier demo workspace.
        overrides: Dotted-key params overrides written into the workspace's ``params.yaml``.

    Returns:
        The absolute workspace path.

    Raises:
        ConfigError: ``workdir`` exists and is not a demo workspace, or the repository's
            pipeline files are missing (``prlp`` not installed from a source checkout).
    """
    import yaml

    root = workdir.resolve()
    if not (REPO_ROOT / "dvc.yaml").exists():
        raise ConfigError(f"{REPO_ROOT}: no dvc.yaml (the demo needs a source checkout of prlp)")
    if root.exists():
        if not (root / MARKER).exists() and any(root.iterdir()):
            raise ConfigError(
                located(root, f"exists and is not a demo workspace (no {MARKER}): pick another")
            )
        shutil.rmtree(root)
    root.mkdir(parents=True)
    (root / MARKER).write_text("prlp demo workspace: deleted and recreated by `prlp demo`\n")
    # the stages depend on the code they run (prlp/<package> in dvc.yaml): give them a copy
    shutil.copytree(
        REPO_ROOT / "prlp", root / "prlp", ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
    )
    for name in PROJECT_FILES:
        if (REPO_ROOT / name).exists() and not name.startswith(".dvc/"):
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / name, root / name)
    params = yaml.safe_load((root / "params.yaml").read_text()) or {}
    for dotted, value in overrides.items():
        node = params
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    header = "# prlp demo: the repository's params.yaml with the demo's overrides (prlp/demo.py)\n"
    (root / "params.yaml").write_text(header + yaml.safe_dump(params, sort_keys=False))
    from prlp.config import load_params

    load_params(root / "params.yaml")  # a bad override fails now, not minutes later in a stage
    with (root / ".gitignore").open("a") as fh:
        fh.write(f"{MARKER}\n/prlp/\n")
    _git(root, "init", "-q", "-b", "main")
    _git(root, "config", "user.name", "prlp demo")
    _git(root, "config", "user.email", "demo@prlp.invalid")
    from prlp.dvcutil import run_dvc

    run_dvc(["init", "-q"], root)
    for name in PROJECT_FILES:  # DVC's own folder exists only now
        if (REPO_ROOT / name).exists() and name.startswith(".dvc/"):
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / name, root / name)
    run_dvc(["config", "cache.type", "hardlink,copy"], root)  # no 2nd copy of the bags
    run_dvc(["remote", "add", "--default", "demo", ".prlp/dvc-remote"], root)
    (root / ".prlp" / "dvc-remote").mkdir(parents=True)
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "demo project: pipeline files and params")
    return root


def _git(root: Path, *args: str) -> str:
    proc = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise PRLPError(f"`git {' '.join(args[:2])}` failed in {root}: {proc.stderr.strip()}")
    return proc.stdout


@contextlib.contextmanager
def embedded_environment(root: Path, shared: Path | None = None) -> Iterator[dict[str, str]]:
    """Point MLflow, Prefect and DVC at stores inside the workspace (restored afterwards).

    MLflow: ``sqlite:///<root>/.prlp/mlflow.db`` (artifacts in ``.prlp/mlartifacts``); Prefect:
    the ephemeral API with ``PREFECT_HOME=<root>/.prlp/prefect`` (``PREFECT_API_URL`` unset);
    DVC: site cache in ``.prlp``, no analytics. ``shared`` sets ``PRLP_SHARED_DATA``.
    """
    home = root / ".prlp"
    debug = os.environ.get("PRLP_DEBUG") == "1"
    env = {
        "PRLP_HOME": str(home),
        "MLFLOW_TRACKING_URI": f"sqlite:///{home / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "MLFLOW_LOGGING_LEVEL": "INFO" if debug else "ERROR",
        "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false",
        "PREFECT_HOME": str(home / "prefect"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "180",
        # flow and task logs go to the API (the Prefect UI shows them), not to the console:
        # the demo prints one line per stage instead (--debug shows Prefect's console too)
        "PREFECT_LOGGING_LEVEL": "INFO",
        "PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "INFO" if debug else "CRITICAL",
        "DVC_NO_ANALYTICS": "1",
        "DVC_SITE_CACHE_DIR": str(home / "dvc-site-cache"),
        "DO_NOT_TRACK": "1",
    }
    if shared is not None:
        env["PRLP_SHARED_DATA"] = str(shared)
    saved = {key: os.environ.get(key) for key in [*env, "PREFECT_API_URL"]}
    os.environ.update(env)
    os.environ.pop("PREFECT_API_URL", None)
    try:
        yield env
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


# --------------------------------------------------------------------------- inputs


def synthesize_bags(
    landing: Path,
    count: int,
    duration_s: float,
    seed: int,
    *,
    broken: bool = True,
    on_bag: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write ``count`` synthetic drives (+ ``sensors.yaml``) into the landing zone.

    Scenarios, manoeuvres and formats cycle through :data:`DRIVES`; with ``broken`` one
    truncated copy of the first ROS 1 bag is added (a failed upload the ingest must quarantine).

    Args:
        landing: The landing zone.
        count: Drives to write.
        duration_s: Length of each drive (s).
        seed: Drive ``i`` uses ``seed + i``.
        broken: Add the truncated bag.
        on_bag: Called with each bag written.

    Returns:
        The bags written, the broken one last.
    """
    from prlp.bags.sensors import dump_sensors
    from prlp.bags.write import bag_target
    from prlp.sim.drive import DriveOptions, synthetic_sensors, write_drive

    options = DriveOptions()
    landing.mkdir(parents=True, exist_ok=True)
    bags = []
    for i in range(count):
        scenario, maneuver, fmt = DRIVES[i % len(DRIVES)]
        target = bag_target(landing, f"drive_{i:02d}_{scenario}_{maneuver}", fmt)  # type: ignore[arg-type]
        bags.append(
            write_drive(
                target, scenario, fmt, seed + i, duration_s, maneuver=maneuver, options=options
            )
        )
        if on_bag is not None:
            on_bag(target)
    dump_sensors(synthetic_sensors(options), landing / "sensors.yaml")
    if broken:
        first = next((b for b in bags if b.suffix == ".bag"), None)
        if first is not None:
            data = first.read_bytes()
            (landing / "upload_truncated.bag").write_bytes(data[: len(data) // 4])
            bags.append(landing / "upload_truncated.bag")
    return bags


def public_source(root: Path, dataset: str, path: Path) -> Path:
    """Make ``path`` the pipeline's source of a public dataset (a link under ``.prlp/shared``).

    Args:
        root: The workspace.
        dataset: Pipeline dataset name (``kitti``, ``vci-dut``, ``vci-citr``).
        path: The dataset folder.

    Returns:
        The shared-data folder to use as ``PRLP_SHARED_DATA``.

    Raises:
        InputError: ``path`` is not a folder.
    """
    from prlp.dvcutil import SOURCES

    if not path.is_dir():
        raise InputError(located(path, f"no such dataset folder (for {dataset})"))
    shared = root / ".prlp" / "shared"
    shared.mkdir(parents=True, exist_ok=True)
    (shared / SOURCES[dataset].folder).symlink_to(path.resolve(), target_is_directory=True)
    return shared


# --------------------------------------------------------------------------- progress


class StageBoard:
    """One rich progress line per stage: a spinner while it runs, its wall time when done."""

    def __init__(self, console: Any) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self.progress = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(bar_width=10),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("[dim]{task.fields[note]}"),
            console=console,
        )
        self.times: dict[str, float] = {}
        self._tasks: dict[str, Any] = {}
        self._started: dict[str, float] = {}
        self._lock = threading.Lock()

    def __enter__(self) -> StageBoard:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def start(self, name: str, total: int = 1) -> None:
        """Open a stage line (its clock starts now)."""
        with self._lock:
            self._started[name] = time.perf_counter()
            self._tasks[name] = self.progress.add_task(name, total=total, note="")

    def advance(self, name: str, note: str = "") -> None:
        """One more unit of a multi-unit stage is done."""
        self.progress.update(self._tasks[name], advance=1, note=note)

    def done(self, name: str, note: str = "") -> None:
        """Close a stage line: it leaves the live display as a permanent line with its time."""
        if name not in self._tasks:
            self.start(name)
        with self._lock:
            if name in self.times:
                return
            self.times[name] = time.perf_counter() - self._started[name]
            self.progress.remove_task(self._tasks[name])
            self.progress.console.print(
                f"[green]✓[/] {name:<46} {self.times[name]:6.1f} s  [dim]{note}[/]",
                highlight=False,
            )

    def fail(self, name: str, note: str) -> None:
        """Close a stage line as failed."""
        if name not in self._tasks:
            self.start(name)
        with self._lock:
            self.progress.remove_task(self._tasks[name])
            elapsed = time.perf_counter() - self._started[name]
            self.progress.console.print(
                f"[red]✗ {name:<46} {elapsed:6.1f} s  {note}[/]",
                highlight=False,
            )


class Follower:
    """Ticks a sequence of stage lines as the files marking each stage's end appear.

    The nightly flow runs in this thread; a polling thread watches the workspace (DVC writes
    every stage's outputs when the stage ends) and opens the next line when one closes.
    """

    def __init__(
        self,
        board: StageBoard,
        root: Path,
        stages: list[tuple[str, str | None]],
        note: Callable[[str], str] | None = None,
    ) -> None:
        self.board, self.root, self.stages = board, root, list(stages)
        self.note = note or (lambda _label: "")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="prlp-demo-watch", daemon=True)
        self._i = 0

    def __enter__(self) -> Follower:
        self.board.start(self.stages[0][0])
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _advance(self) -> bool:
        label, marker = self.stages[self._i]
        if marker is None or not (self.root / marker).exists():
            return False
        self.board.done(label, self.note(label))
        self._i += 1
        if self._i < len(self.stages):
            self.board.start(self.stages[self._i][0])
        return self._i < len(self.stages)

    def _poll(self) -> None:
        while not self._stop.wait(0.5):
            while self._i < len(self.stages) and self._advance():
                pass

    def finish(self, ok: bool, note: str = "") -> None:
        """Close the remaining lines: done if their output exists (or ``ok``), else failed."""
        self._stop.set()
        self._thread.join(timeout=5)
        while self._i < len(self.stages) and self._advance():
            pass
        for label, marker in self.stages[self._i :]:
            if ok or (marker is not None and (self.root / marker).exists()):
                self.board.done(label, note if marker is None else self.note(label))
            else:
                self.board.fail(label, note)  # the stage that broke; later ones never ran
                break
        self._i = len(self.stages)


def pipeline_stages(dataset: str) -> list[tuple[str, str | None]]:
    """(line, file marking its end) of the nightly flow's stages, in order."""
    ds = dataset
    if ds == "bags":
        first = (
            "nightly: ingest bags, dvc add + push",
            "data/external/bags.json",  # written by the first stage of `dvc repro`
        )
    else:
        first = ("nightly: start, link the dataset", f"data/external/{ds}.json")
    return [
        first,
        (f"dvc repro: import {ds} → tracks", f"data/interim/{ds}/tracks.parquet"),
        ("dvc repro: features (6.5 fps, LOWESS, TTC)", f"data/processed/{ds}/features.parquet"),
        ("dvc repro: train LSTM trajectory model", f"models/{ds}/trajectory.pt"),
        ("dvc repro: ADE study, LSTM vs CV", f"data/metrics/{ds}/trajectory.json"),
        ("dvc repro: risk levels (clustering)", f"data/metrics/{ds}/clustering.json"),
        ("dvc repro: SVM classifiers", f"data/metrics/{ds}/classifier.json"),
        ("dvc repro: end-to-end risk evaluation", f"data/metrics/{ds}/risk.json"),
        ("dvc repro: assemble predictor, merge metrics", "metrics/risk.json"),
        ("MLflow run, registry, promotion gate", None),
    ]


# --------------------------------------------------------------------------- the demo


def run_demo(
    workdir: Path = Path(".prlp/demo"),
    data: str | None = None,
    data_path: Path | None = None,
    bags: int = 5,
    duration_s: float = 12.0,
    seed: int = 42,
    *,
    overrides: Mapping[str, Any] | None = None,
    broken_bag: bool = True,
    console: Any = None,
) -> DemoSummary:
    """Run the demo end to end and print its summary.

    Args:
        workdir: The demo workspace (recreated).
        data: ``kitti`` | ``vci`` (| ``vci-dut`` | ``vci-citr``) to use a public dataset
            instead of synthetic bags; None = synthetic bags.
        data_path: Folder of that public dataset.
        bags: Synthetic drives to write.
        duration_s: Length of each drive (s).
        seed: Seed of the drives (drive ``i`` uses ``seed + i``) and of the pipeline.
        overrides: More dotted-key params overrides (on top of :data:`DEMO_PARAMS`).
        broken_bag: Add one truncated bag that the ingest must quarantine.
        console: A rich console (default: a new one on stdout).

    Returns:
        The summary.

    Raises:
        ConfigError: Bad options (``--data`` without a path, a non-demo workdir).
        PRLPError: A stage failed (the message names it).
    """
    from rich.console import Console

    console = console or Console()
    t0 = time.perf_counter()
    if data is None and data_path is not None:
        raise ConfigError(f"{data_path}: a dataset folder needs --data kitti|vci")
    if data is not None and data not in PUBLIC:
        raise ConfigError(f"--data {data!r}: expected kitti or vci (or vci-dut, vci-citr)")
    if data is not None and data_path is None:
        raise ConfigError(f"--data {data} needs the dataset folder PATH")
    dataset = "bags"
    if data is not None and data_path is not None:
        citr = data == "vci" and "citr" in data_path.name.lower()
        dataset = "vci-citr" if citr else PUBLIC[data]
    gate = SYNTHETIC_GATE if data is None else {}
    params = {**DEMO_PARAMS, **gate, "seed": seed, "datasets": [dataset], **(overrides or {})}
    console.rule(f"[bold]prlp demo[/] · dataset {dataset} · workspace {workdir}")
    with StageBoard(console) as board:
        label = "workspace: git, dvc init, params, DVC remote"
        board.start(label)
        root = prepare_workspace(workdir, params)
        shared = public_source(root, dataset, data_path) if data_path is not None else None
        board.done(label, str(root))
        summary = DemoSummary(workspace=root, dataset=dataset)
        with embedded_environment(root, shared):
            summary.tracking_uri = os.environ["MLFLOW_TRACKING_URI"]
            summary.prefect_home = Path(os.environ["PREFECT_HOME"])
            if data is None:
                label = f"synthesise {bags} drives x {duration_s:g} s (3 bag formats)"
                board.start(label, total=bags)
                landing = root / "data" / "landing"
                written = synthesize_bags(
                    landing,
                    bags,
                    duration_s,
                    seed,
                    broken=broken_bag,
                    on_bag=lambda bag: board.advance(label, bag.name),
                )
                extra = " + 1 truncated upload" if len(written) > bags else ""
                board.done(label, f"{_size(landing) / 1e6:.0f} MB{extra}")
            result = _nightly(board, root, dataset, force=data is not None)
            _collect(summary, root, dataset, result)
            _predict(board, root, summary)
            _report(board, root, summary)
        summary.stages = dict(board.times)
    summary.wall_s = time.perf_counter() - t0
    print_summary(summary, console)
    return summary


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _nightly(board: StageBoard, root: Path, dataset: str, *, force: bool) -> Any:
    """Run the nightly flow on the ephemeral API; the stage lines tick as outputs appear."""
    from prefect.settings import (
        PREFECT_HOME,
        PREFECT_LOGGING_LEVEL,
        PREFECT_SERVER_ANALYTICS_ENABLED,
        temporary_settings,
    )

    from flows.nightly import nightly

    manifest = root / "data" / "interim" / "bags.manifest.parquet"

    def note(label: str) -> str:
        if label.startswith("nightly: ingest") and manifest.exists():
            import pandas as pd

            counts = pd.read_parquet(manifest)["status"].value_counts()
            return (
                f"{counts.get('ingested', 0)} ingested, {counts.get('quarantined', 0)} quarantined"
            )
        return ""

    settings = {
        PREFECT_HOME: os.environ["PREFECT_HOME"],
        PREFECT_LOGGING_LEVEL: os.environ["PREFECT_LOGGING_LEVEL"],
        PREFECT_SERVER_ANALYTICS_ENABLED: False,
    }
    with (
        temporary_settings(updates=settings),
        Follower(board, root, pipeline_stages(dataset), note) as follower,
    ):
        try:
            state = nightly(project_dir=str(root), force_retrain=force, return_state=True)
        except BaseException:
            follower.finish(False, "interrupted")
            raise
        ok = state.is_completed()
        result = state.result(raise_on_failure=False)
        if ok and getattr(result, "retrain", None) is not None:
            r = result.retrain
            follower.finish(
                True, f"prlp-risk v{r.version} {'promoted' if r.promoted else 'rejected'}"
            )
        else:
            follower.finish(False, "failed")
    if not ok:
        detail = str(result).strip().splitlines()[0] if str(result).strip() else state.name
        raise PRLPError(f"nightly flow {state.name.lower()}: {detail}")
    if result.retrain is None:
        raise PRLPError(f"nightly flow did not retrain: {result.skipped_reason}")
    return result


def _collect(summary: DemoSummary, root: Path, dataset: str, result: Any) -> None:
    """Fill the summary from the flow's result and the workspace's tables and metrics."""
    import pandas as pd

    from prlp.io import read_json

    summary.ingested = list(result.ingest.ingested)
    summary.quarantined = dict(result.ingest.quarantined)
    tracks = pd.read_parquet(root / "data" / "interim" / dataset / "tracks.parquet")
    features = pd.read_parquet(root / "data" / "processed" / dataset / "features.parquet")
    summary.pedestrians = int(tracks["track_id"].nunique())
    summary.interacting = int(features["track_id"].nunique())
    summary.states = len(features)
    traj = read_json(root / "metrics" / "trajectory.json").get(dataset, {})
    summary.t_pred = int(traj.get("t_pred", 5))
    horizons = traj.get("t_pred_study") or list(range(1, 9))
    if summary.t_pred in horizons:
        i = horizons.index(summary.t_pred)
        summary.ade_lstm = float(traj["ade"]["lstm"][i])
        summary.ade_cv = float(traj["ade"]["cv"][i])
    risk = read_json(root / "metrics" / "risk.json").get(dataset, {})
    summary.accuracy = float(risk.get("accuracy", float("nan")))
    summary.errors = {k: float(v) for k, v in risk.get("error", {}).items()}
    from prlp.config import load_params

    summary.gate = load_params(root / "params.yaml").gate.model_dump()
    retrain = result.retrain
    summary.run_id, summary.version = retrain.run_id, retrain.version
    summary.promoted, summary.reason = bool(retrain.promoted), retrain.reason
    from prlp.registry.client import make_client
    from prlp.registry.promotion import version_by_alias

    champion = version_by_alias(make_client(), "prlp-risk", "champion")
    summary.champion = champion.version if champion is not None else None


def _predict_input(root: Path, summary: DemoSummary) -> tuple[Path, Path | None]:
    """The bag with the most tracks (synthetic drives), else one scene's tracks table."""
    import pandas as pd

    from prlp.io import write_parquet

    if summary.dataset == "bags":
        manifest = pd.read_parquet(root / "data" / "interim" / "bags.manifest.parquet")
        good = manifest[manifest["status"] == "ingested"].copy()
        # the drive with the most pedestrians interacting with the ego vehicle (feature tracks)
        features = pd.read_parquet(root / "data" / "processed" / "bags" / "features.parquet")
        interacting = features.groupby("scene")["track_id"].nunique()
        good["interacting"] = [interacting.get(Path(n).stem, 0) for n in good["name"]]
        good = good.sort_values(["interacting", "tracks", "name"], ascending=[False, False, True])
        if not good.empty:
            sensors = root / "data" / "raw" / "sensors.yaml"
            return root / str(good.iloc[0]["path"]), sensors if sensors.exists() else None
    tracks = pd.read_parquet(root / "data" / "interim" / summary.dataset / "tracks.parquet")
    scene = tracks.groupby("scene")["track_id"].nunique().sort_values(ascending=False).index[0]
    out = root / "predict" / "scene.tracks.parquet"
    write_parquet(tracks[tracks["scene"] == scene].reset_index(drop=True), out)
    return out, None


def _predict(board: StageBoard, root: Path, summary: DemoSummary) -> None:
    """``prlp predict --model models:/prlp-risk@champion`` on one input (the CLI's own code)."""
    from prlp.commands.demo import predict

    label = "prlp predict + risk timelines"
    board.start(label)
    source, sensors = _predict_input(root, summary)
    model = (
        "models:/prlp-risk@champion" if summary.champion else f"models:/prlp-risk/{summary.version}"
    )
    out = root / "predict" / "risk.parquet"
    figures = root / "predict" / "figures"
    predict(
        source=source,
        model=model,
        out=out,
        figures=figures,
        max_figures=4,
        sensors=sensors,
        params_file=root / "params.yaml",
    )
    summary.predicted, summary.risk_table, summary.predict_model = source, out, model
    summary.figures = sorted(figures.glob("*.png")) if figures.is_dir() else []
    board.done(label, f"{source.name}: {len(summary.figures)} figures")


def _report(board: StageBoard, root: Path, summary: DemoSummary) -> None:
    """Data summary (Table I, Fig. 6), gate record, the HTML report, logged to the MLflow run."""
    import pandas as pd

    from prlp.io import write_json
    from prlp.registry.client import make_client
    from prlp.report.html import build_report
    from prlp.report.summary import feature_quantiles, plot_feature_distributions, table_one

    label = "HTML report, logged to MLflow"
    board.start(label)
    metrics = root / "metrics"
    features = pd.read_parquet(root / "data" / "processed" / summary.dataset / "features.parquet")
    table = table_one(features)
    write_json(
        {
            "table_i": {k: dict(v) for k, v in table.to_dict(orient="index").items()},
            "quantiles": feature_quantiles(features),
        },
        root / "reports" / "stats.json",
    )
    plot_feature_distributions(features, root / "plots" / "data" / "feature_distributions.png")
    client = make_client()
    tags = client.get_run(summary.run_id).data.tags
    import json

    numbers = json.loads(tags.get("prlp.gate.numbers", "{}") or "{}")
    gate = {
        "promote": summary.promoted,
        "reason": summary.reason,
        "version": summary.version,
        "champion": summary.champion,
        "checks": numbers.get("checks", []),
    }
    write_json(gate, root / "reports" / "gate.json")
    for name in ("trajectory", "clustering", "classifier", "risk"):
        shutil.copy2(metrics / f"{name}.json", root / "reports" / f"{name}.json")
    verdict = "champion" if summary.promoted else "not promoted"
    summary.report = build_report(
        root / "reports",
        root / "plots",
        root / "reports" / "report.html",
        title=f"PRLP demo run report ({summary.dataset})",
        extra_figures=summary.figures,
        meta={
            "MLflow run": summary.run_id,
            "prlp-risk version": f"{summary.version} ({verdict})",
            "dataset": summary.dataset,
            "workspace": str(root),
        },
    )
    client.log_artifact(summary.run_id, str(summary.report), "report")
    board.done(label, str(summary.report))


def _fmt(value: float, unit: str = "") -> str:
    return "n/a" if value != value else f"{value:.3f}{unit}"


def print_summary(summary: DemoSummary, console: Any) -> None:
    """The demo's closing summary (rich)."""
    from rich.table import Table

    table = Table(title=f"prlp demo summary ({summary.dataset})", show_header=False)
    table.add_column(style="bold")
    table.add_column()
    if summary.dataset == "bags":
        quarantined = "; ".join(
            f"{k}: {v.split(': ', 1)[-1].split(' (')[0]}" for k, v in summary.quarantined.items()
        )
        table.add_row("bags ingested", str(len(summary.ingested)))
        table.add_row("bags quarantined", f"{len(summary.quarantined)} {quarantined}".strip())
    table.add_row(
        "pedestrians tracked",
        f"{summary.pedestrians} tracks; {summary.interacting} interacting with the ego vehicle "
        f"({summary.states} states at 6.5 fps)",
    )
    ratio = summary.ade_lstm / summary.ade_cv if summary.ade_cv else float("nan")
    table.add_row(
        f"ADE at T_pred={summary.t_pred}",
        f"LSTM {_fmt(summary.ade_lstm, ' m')} vs constant velocity {_fmt(summary.ade_cv, ' m')}"
        f" (ratio {_fmt(ratio)})",
    )
    table.add_row("end-to-end risk accuracy", _fmt(summary.accuracy))
    for level in ("Dangerous", "Alert"):
        table.add_row(f"{level} miss rate", _fmt(summary.errors.get(level, float("nan"))))
    verdict = "[green]promoted[/]" if summary.promoted else "[red]not promoted[/]"
    table.add_row("gate", f"prlp-risk v{summary.version} {verdict}: {summary.reason}")
    table.add_row(
        "gate thresholds",
        f"Dangerous miss rate < {summary.gate.get('max_dangerous_error', float('nan')):g}, "
        f"Alert miss rate < {summary.gate.get('max_alert_error', float('nan')):g}",
    )
    table.add_row("champion", f"prlp-risk v{summary.champion}" if summary.champion else "none")
    where = summary.figures[0].parent if summary.figures else "-"
    table.add_row(
        "prlp predict",
        f"{summary.predict_model} on {summary.predicted}\n→ {summary.risk_table}"
        f"\n→ {len(summary.figures)} risk timelines in {where}",
    )
    table.add_row("wall time", f"{summary.wall_s:.0f} s ({summary.wall_s / 60:.1f} min)")
    console.print(table)
    # commands on lines of their own, never wrapped, so that they copy and paste
    for what, text in (
        ("HTML report", str(summary.report)),
        ("MLflow UI", summary.mlflow_ui),
        ("Prefect UI", summary.prefect_ui),
    ):
        console.print(f"[bold]{what}:[/]", text, soft_wrap=True, highlight=False)
