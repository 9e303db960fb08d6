"""``prlp demo``: the platform end to end on one machine, two nights, the production gate.

With the synthetic fleet (default), :func:`run_demo`

1. builds a throw-away project (:mod:`flows.demo.workspace`: git, ``dvc init``, params with
   :data:`DEMO_PARAMS`, a local DVC remote, embedded MLflow/Prefect stores);
2. **night 1**: writes the fleet history (earlier drives, already perceived: tracks partitions
   in the ingest's store, see :mod:`flows.demo.inputs`) and lands the night's new drives as
   bags (three formats, plus a truncated upload); runs the production nightly flow: the ingest
   perceives the new bags through the real pipeline, ``dvc repro`` trains and evaluates on
   history + new drives, MLflow logs the run, the production gate promotes the first champion,
   the retrain flow builds the run report;
3. **night 2**: lands more drives and runs the nightly flow again: the challenger is compared
   with the champion by the same gate;
4. runs ``prlp predict`` with ``models:/prlp-risk@champion`` (risk timelines);
5. prints both nights' numbers, the gate's decisions and the commands that open the UIs.

With ``--data kitti|vci PATH`` one night runs on that public dataset instead.

The gate is the production one (``params.yaml``): when it refuses, the summary says which
number failed; that is a result, not a failure of the demo. Exit codes (``prlp demo``): 0 the
demo ran through (whatever the gate decided), 1 a stage of the demo failed (the summary says
which) or an option is invalid, 2 a command-line usage error.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flows.demo.collect import collect_night
from flows.demo.inputs import synthesize_bags, write_history
from flows.demo.nights import predict_with_champion, run_night
from flows.demo.progress import StageBoard
from flows.demo.summary import DemoSummary, NightSummary, print_summary
from flows.demo.workspace import embedded_environment, prepare_workspace, public_source
from prlp.errors import ConfigError, PRLPError

__all__ = ["DEMO_PARAMS", "FLEET", "PUBLIC", "run_demo"]

DEMO_PARAMS: dict[str, Any] = {
    "trajectory.epochs": 8,
    "trajectory.min_steps": 600,
    "trajectory.folds": 3,
    "trajectory.repeats": 1,
    "risk.folds": 3,
    "risk.repeats": 1,
    "risk.bootstrap": 100,
    "risk.clustering.k_max": 6,
    "risk.clustering.stability_resamples": 3,
    "risk.clustering.silhouette_sample": 1000,
    "risk.clustering.nystrom_components": 150,
    "risk.classifier.folds": 3,
    "risk.classifier.max_train_states": 4000,
    "risk.classifier.speed_rows": 5000,
    "orchestration.git_commit": True,
    "orchestration.retry_delay_s": 0.5,
}
"""Params overrides of the demo: study sizes only (folds, repeats, steps, subsamples) so that
two nights fit in minutes on two cores. The method, the features and the gate are
``params.yaml``'s."""

FLEET: dict[str, Any] = {
    "history_drives": 48,
    "history_s": 30.0,
    "bags_per_night": 3,
    "bag_s": 20.0,
}
"""Size of the synthetic fleet: drives of the history (already tracks) and bags per night."""

PUBLIC: dict[str, str] = {
    "kitti": "kitti",
    "vci": "vci-dut",
    "vci-dut": "vci-dut",
    "vci-citr": "vci-citr",
}
"""``--data`` word → pipeline dataset name (``vci`` is VCI-DUT; ``vci-citr`` the CITR part)."""


def _dataset(data: str | None, data_path: Path | None) -> str:
    if data is None and data_path is not None:
        raise ConfigError(f"{data_path}: a dataset folder needs --data kitti|vci")
    if data is not None and data not in PUBLIC:
        raise ConfigError(f"--data {data!r}: expected kitti or vci (or vci-dut, vci-citr)")
    if data is not None and data_path is None:
        raise ConfigError(f"--data {data} needs the dataset folder PATH")
    if data is None or data_path is None:
        return "bags"
    citr = data == "vci" and "citr" in data_path.name.lower()
    return "vci-citr" if citr else PUBLIC[data]


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run_demo(
    workdir: Path = Path(".prlp/demo"),
    data: str | None = None,
    data_path: Path | None = None,
    seed: int = 42,
    *,
    nights: int = 2,
    history_drives: int | None = None,
    bags_per_night: int | None = None,
    bag_s: float | None = None,
    overrides: Mapping[str, Any] | None = None,
    broken_bag: bool = True,
    console: Any = None,
) -> DemoSummary:
    """Run the demo end to end and print its summary (see the module docstring).

    Args:
        workdir: The demo workspace (recreated).
        data: ``kitti`` | ``vci`` (| ``vci-dut`` | ``vci-citr``): a public dataset instead of
            the synthetic fleet (one night); None = the synthetic fleet.
        data_path: Folder of that public dataset.
        seed: Seed of the fleet and of the pipeline.
        nights: Nights of the synthetic fleet (1 or 2).
        history_drives: Drives of the fleet history (default :data:`FLEET`).
        bags_per_night: New bags each night (default :data:`FLEET`).
        bag_s: Length of each new bag (s).
        overrides: More dotted-key params overrides (on top of :data:`DEMO_PARAMS`).
        broken_bag: Add one truncated bag on night 1 that the ingest must quarantine.
        console: A rich console (default: a new one on stdout).

    Returns:
        The summary (``failed`` says what failed, if anything did; the rest is still filled).

    Raises:
        ConfigError: Bad options (``--data`` without a path, a non-demo workdir).
    """
    from rich.console import Console

    console = console or Console()
    t0, c0 = time.perf_counter(), _cpu_s()
    dataset = _dataset(data, data_path)
    if nights not in (1, 2):
        raise ConfigError(f"--nights {nights}: expected 1 or 2")
    fleet = dict(FLEET)
    for key, value in (
        ("history_drives", history_drives),
        ("bags_per_night", bags_per_night),
        ("bag_s", bag_s),
    ):
        if value is not None:
            fleet[key] = value
    params = {**DEMO_PARAMS, "seed": seed, "datasets": [dataset], **(overrides or {})}
    console.rule(f"[bold]prlp demo[/] · dataset {dataset} · workspace {workdir}")
    summary: DemoSummary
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
            try:
                _nights(board, root, dataset, summary, fleet, seed, nights, broken_bag)
                _predict(board, root, summary)
            except Exception as exc:  # a failed stage: say which, still show the rest
                text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                kind = "" if isinstance(exc, PRLPError) else f"{type(exc).__name__}: "
                summary.failed = kind + text
        summary.stages = dict(board.times)
    summary.wall_s = time.perf_counter() - t0
    summary.cpu_s = _cpu_s() - c0
    print_summary(summary, console)
    return summary


def _nights(
    board: StageBoard,
    root: Path,
    dataset: str,
    summary: DemoSummary,
    fleet: dict[str, Any],
    seed: int,
    nights: int,
    broken_bag: bool,
) -> None:
    from prlp.config import load_params

    params = load_params(root / "params.yaml")
    count = 1 if dataset != "bags" else nights
    history = None
    for night in range(1, count + 1):
        started = time.perf_counter()
        record = NightSummary(night=night)
        record.champion_before = summary.nights[-1].champion if summary.nights else None
        if dataset == "bags":
            if night == 1 and fleet["history_drives"] > 0:
                label = f"fleet history: {fleet['history_drives']} earlier drives (tracks)"
                board.start(label, total=fleet["history_drives"])
                history = write_history(
                    root / "data" / "interim",
                    fleet["history_drives"],
                    seed + 10_000,
                    fleet["history_s"],
                    max_range_m=params.ingest.max_range_m,
                    on_drive=lambda name, label=label: board.advance(label, name),
                )
                board.done(label, f"{history.tracks} tracks, {history.seconds / 60:.0f} min")
            n_bags = fleet["bags_per_night"]
            label = f"night {night} · land {n_bags} new drives as bags ({fleet['bag_s']:g} s)"
            board.start(label, total=n_bags)
            written = synthesize_bags(
                root / "data" / "landing",
                n_bags,
                fleet["bag_s"],
                seed + 1000 * night,
                prefix=f"night{night}",
                broken=broken_bag and night == 1,
                on_bag=lambda bag, label=label: board.advance(label, bag.name),
            )
            record.new_bags = [p.name for p in written]
            board.done(label, ", ".join(record.new_bags))
            record.history_drives = history.drives if history is not None else 0
        result = run_night(board, root, dataset, night, force=dataset != "bags")
        summary.nights.append(record)
        collect_night(record, root, dataset, result)
        record.wall_s = time.perf_counter() - started


def _predict(board: StageBoard, root: Path, summary: DemoSummary) -> None:
    last = summary.nights[-1]
    # only promoted versions load (prlp.registry.serving): without a champion, the saved predictor
    model = (
        "models:/prlp-risk@champion"
        if last.champion
        else str(root / "models" / summary.dataset / "predictor")
    )
    label = f"prlp predict {model} + risk timelines"
    board.start(label)
    source, table, figures = predict_with_champion(root, summary.dataset, model)
    summary.predicted, summary.risk_table, summary.figures = source, table, figures
    summary.predict_model = model
    board.done(label, f"{source.name}: {len(figures)} figures")
