"""CLI commands ``prlp perception ...``: score detections and tracks, retrain the LiDAR classifier.

::

    prlp perception evaluate --kitti ../shared/data/sensors          # held-out, LiDAR and fused
    prlp perception evaluate --bag drive.mcap                        # simulator truth beside it
    prlp perception evaluate --tracks tracks.parquet --truth truth.parquet
    prlp perception train-classifier ../shared/data/sensors -o model.json

``evaluate`` prints recall, precision, position RMSE (and identity switches for tracks) of
pedestrians within ``--max-range`` (KITTI: also in the camera's view, where labels exist) and
writes them as JSON with ``--output``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from prlp.commands.options import ParamsOpt
from prlp.errors import InputError, located

app = typer.Typer(
    help="Perception: score detections and tracks against labels, retrain the LiDAR classifier.",
    no_args_is_help=True,
)


def _say(message: str) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold]prlp perception[/bold] {message}")


def _line(name: str, m: dict[str, Any]) -> str:
    parts = [f"{name:28s}", f"gt {m['gt']:.0f}", f"tp {m['tp']:.0f}", f"fp {m['fp']:.0f}"]
    parts += [f"recall {m['recall']:.3f}", f"precision {m['precision']:.3f}"]
    parts += [f"rmse {m['rmse']:.3f} m"]
    if "idsw" in m:
        parts += [f"idsw {m['idsw']:.0f}"]
    return "  ".join(parts)


@app.command("evaluate")
def evaluate(
    kitti: Annotated[
        Path | None, typer.Option("--kitti", help="Folder of labelled KITTI object frames.")
    ] = None,
    bag: Annotated[
        Path | None,
        typer.Option("--bag", help="A simulator bag (its <bag>.truth.parquet beside it)."),
    ] = None,
    tracks: Annotated[
        Path | None, typer.Option("--tracks", help="A tracks table to score (with --truth).")
    ] = None,
    truth: Annotated[
        Path | None, typer.Option("--truth", help="Truth tracks table (frame, track_id, x, y).")
    ] = None,
    max_range: Annotated[
        float, typer.Option("--max-range", min=0.1, help="Counted range (m).")
    ] = 25.0,
    max_distance: Annotated[
        float,
        typer.Option("--max-distance", min=0.01, help="Largest distance of a match (m)."),
    ] = 1.0,
    held_out: Annotated[
        bool,
        typer.Option(
            "--held-out/--shipped",
            help="KITTI: refit the classifier without each frame (default) or use the shipped one.",
        ),
    ] = True,
    ignore_cyclists: Annotated[
        bool, typer.Option("--ignore-cyclists", help="KITTI: cyclists count neither way.")
    ] = False,
    lidar_only: Annotated[
        bool, typer.Option("--lidar-only", help="KITTI: skip the fused (camera) pass.")
    ] = False,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="JSON to write.")] = None,
    params: ParamsOpt = None,
) -> None:
    """Recall, precision, position RMSE (and ID switches) against labels or simulator truth."""
    from prlp.config import load_params
    from prlp.io import missing_as_null, write_json

    if sum(x is not None for x in (kitti, bag, tracks)) != 1:
        raise InputError("give exactly one of --kitti, --bag or --tracks (with --truth)")
    cfg = load_params(params)
    result: dict[str, Any]
    if kitti is not None:
        from prlp.perception.kitti_eval import evaluate_kitti
        from prlp.perception.kitti_object import find_scans

        if not kitti.is_dir():
            raise InputError(located(kitti, "not a folder"))
        if not find_scans(kitti):  # pedestrian-free drives alone score no recall
            raise InputError(located(kitti, "no labelled KITTI object frame found"))
        modes = ("lidar",) if lidar_only else ("lidar", "fusion")
        _say(f"KITTI frames under {kitti} ({'held-out' if held_out else 'shipped'} classifier)")
        result = evaluate_kitti(
            kitti,
            cfg.ingest,
            seed=cfg.seed,
            modes=modes,
            held_out=held_out,
            max_range=max_range,
            max_distance=max_distance,
            ignore_cyclists=ignore_cyclists,
        )
        for mode in modes:
            typer.echo(_line(f"kitti {mode}", result[mode]["pooled"]))
    else:
        from prlp.io import read_parquet
        from prlp.perception.evaluate import evaluate_tracks

        if bag is not None:
            from prlp.bags.stream import iter_frames
            from prlp.perception.pipeline import perceive
            from prlp.sim.drive import truth_path

            if not bag.exists():
                raise InputError(located(bag, "no such bag"))
            truth = truth if truth is not None else truth_path(bag)
            if not truth.is_file():
                raise InputError(located(truth, "truth table not found (pass --truth)"))
            pred = perceive(iter_frames(bag), cfg.ingest, scene=bag.stem)
        else:
            if truth is None or tracks is None:
                raise InputError("--tracks needs --truth")
            pred = read_parquet(tracks)
            _require_columns(pred, ("frame", "track_id", "x", "y"), tracks)
        truth_df = read_parquet(truth)
        _require_columns(truth_df, ("frame", "track_id", "x", "y"), truth)
        result = {
            "tracks": evaluate_tracks(
                pred, truth_df, max_distance=max_distance, max_range=max_range
            )
        }
        typer.echo(_line("tracks", result["tracks"]))
    if output is not None:
        write_json(missing_as_null(result), output)  # a rate with nothing to count is null
        _say(f"wrote {output}")


@app.command("train-classifier")
def train_classifier(
    folder: Annotated[Path, typer.Argument(help="Folder of labelled KITTI object frames.")],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="JSON model (default: the shipped one).")
    ] = None,
    params: ParamsOpt = None,
) -> None:
    """Refit the LiDAR pedestrian classifier on the frames plus the simulator (JSON model)."""
    from prlp.config import load_params
    from prlp.perception.classifier import SHIPPED
    from prlp.perception.kitti_object import find_scans
    from prlp.perception.train_classifier import train

    if not folder.is_dir():
        raise InputError(located(folder, "not a folder"))
    if output is not None and output.is_dir():  # known before minutes of training
        raise InputError(located(output, "is a directory, not the model file (-o)"))
    if not find_scans(folder):  # a model of simulated scans alone must not replace the shipped one
        raise InputError(located(folder, "no labelled KITTI object frame found"))
    cfg = load_params(params)
    model = train(folder, cfg.ingest.lidar, cfg.seed)
    path = model.save(output or SHIPPED)
    pooled = model.info.get("leave_one_frame_out", {}).get("pooled")
    if pooled:
        typer.echo(_line("held-out (LiDAR only)", pooled))
    _say(f"wrote {path}")


def _require_columns(table: Any, columns: tuple[str, ...], path: Path) -> None:
    """Refuse a tracks/truth table that lacks a column the scoring reads."""
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise InputError(located(path, f"missing column(s) {', '.join(missing)}"))
