"""One night of the demo: the production nightly flow on the workspace, followed line by line.

:func:`run_night` runs :func:`flows.nightly.nightly` (ingest the landing zone → ``dvc add`` /
``push`` → ``dvc repro`` → MLflow run → registered models → promotion gate → run report) on
Prefect's ephemeral API, while a :class:`~flows.demo.progress.Follower` ticks the pipeline's
stages as their outputs appear. :func:`predict_with_champion` runs ``prlp predict`` (the CLI's
own code) with ``models:/prlp-risk@champion`` on one input.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from flows.demo.progress import Follower, StageBoard, pipeline_stages
from prlp.errors import PRLPError

__all__ = ["predict_input", "predict_with_champion", "run_night"]


def run_night(board: StageBoard, root: Path, dataset: str, night: int, *, force: bool) -> Any:
    """Run the nightly flow once; return its result (ingest summary and retrain result).

    Raises:
        PRLPError: The flow failed or did not retrain (the message says why).
    """
    from prefect.settings import (
        PREFECT_HOME,
        PREFECT_LOGGING_LEVEL,
        PREFECT_SERVER_ANALYTICS_ENABLED,
        temporary_settings,
    )

    from flows.nightly import nightly

    manifest = root / "data" / "interim" / "manifest.parquet"

    def note(label: str) -> str:
        if "nightly: ingest" in label and manifest.exists():
            import pandas as pd

            counts = pd.read_parquet(manifest)["status"].value_counts()
            good, bad = counts.get("ingested", 0), counts.get("quarantined", 0)
            return f"store: {good} drives, {bad} quarantined"
        return ""

    settings = {
        PREFECT_HOME: os.environ["PREFECT_HOME"],
        PREFECT_LOGGING_LEVEL: os.environ["PREFECT_LOGGING_LEVEL"],
        PREFECT_SERVER_ANALYTICS_ENABLED: False,
    }
    stages = [(f"night {night} · {label}", marker) for label, marker in pipeline_stages(dataset)]
    with (
        temporary_settings(updates=settings),
        Follower(board, root, stages, note) as follower,
    ):
        try:
            state = nightly(project_dir=str(root), force_retrain=force, return_state=True)
        except BaseException:
            follower.finish(False, "interrupted")
            raise
        ok = state.is_completed()
        result = state.result(raise_on_failure=False)
        retrain = getattr(result, "retrain", None) if ok else None
        if retrain is not None:
            verdict = "promoted" if retrain.promoted else "not promoted"
            follower.finish(True, f"prlp-risk v{retrain.version} {verdict}")
        else:
            follower.finish(False, "failed")
    if not ok:
        raise PRLPError(f"night {night}: nightly flow {state.name.lower()}: {_cause(result)}")
    if result.retrain is None:
        raise PRLPError(f"night {night}: the nightly flow did not retrain: {result.skipped_reason}")
    return result


def _cause(result: Any) -> str:
    """The informative line of a failure: its first line plus the last error line in it."""
    lines = [ln.strip() for ln in str(result).strip().splitlines() if ln.strip()]
    if not lines:
        return "failed"
    errors = [ln for ln in lines[1:] if "error" in ln.lower()]
    return lines[0] + (f" … {errors[-1]}" if errors else "")


def predict_input(root: Path, dataset: str) -> tuple[Path, Path | None]:
    """A bag of the last night with the most interacting pedestrians, else one scene's tracks."""
    import pandas as pd

    from prlp.io import write_parquet

    if dataset == "bags":
        features = pd.read_parquet(root / "data" / "processed" / "bags" / "features.parquet")
        raw = root / "data" / "raw"
        skip = (".json", ".yaml", ".truth.parquet", ".dvc")
        found = sorted(raw.iterdir()) if raw.is_dir() else []
        bags = [p for p in found if not p.name.endswith(skip)]
        interacting = features.groupby("scene")["track_id"].nunique()
        from prlp.bags.partitions import scene_name

        def score(bag: Path) -> int:
            stem = scene_name(bag)
            return int(sum(v for s, v in interacting.items() if str(s).startswith(stem + "-")))

        if bags:
            best = max(bags, key=lambda b: (score(b), b.name))
            sensors = raw / "sensors.yaml"
            return best, sensors if sensors.exists() else None
    tracks = pd.read_parquet(root / "data" / "interim" / dataset / "tracks.parquet")
    scene = tracks.groupby("scene")["track_id"].nunique().sort_values(ascending=False).index[0]
    out = root / "predict" / "scene.tracks.parquet"
    write_parquet(tracks[tracks["scene"] == scene].reset_index(drop=True), out)
    return out, None


def predict_with_champion(
    root: Path, dataset: str, model: str, max_figures: int = 4
) -> tuple[Path, Path, list[Path]]:
    """What ``prlp predict --model MODEL --figures`` does, on :func:`predict_input`.

    The same library calls as the CLI command (load the registered model, features of the
    input, predicted risk table, one Fig. 13-style timeline per pedestrian), without importing
    the CLI layer.

    Returns:
        (input, risk table, timeline figures).
    """
    import re

    from prlp.config import load_params
    from prlp.io import write_parquet
    from prlp.predict import input_features, predict_risk
    from prlp.registry.serving import load_risk_model
    from prlp.report.timeline import plot_prediction_timeline

    source, sensors = predict_input(root, dataset)
    params = load_params(root / "params.yaml")
    risk_model = load_risk_model(model, params.mlflow)
    features, _ = input_features(source, params, sensors, risk_model.features, risk_model.ingest)
    risk = predict_risk(risk_model, features)
    out = root / "predict" / "risk.parquet"
    write_parquet(risk, out)
    figures: list[Path] = []
    if len(risk):
        tracks = risk.groupby("track_id").size().sort_values(ascending=False).index[:max_figures]
        for track_id in tracks:
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(track_id))
            figures.append(
                plot_prediction_timeline(
                    risk, str(track_id), root / "predict" / "figures" / f"timeline_{safe}.png"
                )
            )
    return source, out, figures
