"""CLI commands for drive recordings: ``prlp ingest``, ``prlp synth``, ``prlp bag info|ego``.

numpy, pandas and rosbags are imported inside the commands so that ``prlp --help`` stays
instant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from prlp.commands.options import ParamsOpt

bag_app = typer.Typer(
    help="Inspect drive bags (ROS 1 .bag, ROS 2 sqlite3/mcap).", no_args_is_help=True
)

SensorsOpt = Annotated[
    Path | None,
    typer.Option(
        "--sensors",
        help=(
            "Sensors file (roles → topics); default: sensors.yaml beside the bags, else "
            "ingest.sensors, else topics found by message type."
        ),
        dir_okay=False,
    ),
]
BagArg = Annotated[Path, typer.Argument(help="A ROS 1 .bag file or ROS 2 bag folder.")]
_SENSORS_HEADER = """Sensors of the synthetic drives written by `prlp synth` (prlp/sim/drive.py).
Roles map to topics; extrinsics are the fallback when /tf_static lacks a transform."""


def ingest(
    bags: Annotated[list[Path], typer.Argument(help="Bags: ROS 1 .bag files or ROS 2 folders.")],
    outdir: Annotated[
        Path, typer.Option("-o", "--out", help="Store folder (tracks/<bag>.parquet, manifest).")
    ],
    sensors: SensorsOpt = None,
    params: ParamsOpt = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")
    ] = True,
) -> None:
    """Bags → OUTDIR/tracks/<bag>.parquet + OUTDIR/manifest.parquet, merged by bag id.

    A bag already in the manifest with the same ingest params is not read again. Exit code 0:
    every bag ingested; 4 (``EXIT_PARTIAL``): some bag quarantined (the others are committed);
    1: an error (missing path, bad params, a crash): nothing is committed.
    """
    from prlp.bags.ingest import ingest_bags
    from prlp.bags.sensors import sensors_beside
    from prlp.config import load_params
    from prlp.errors import EXIT_PARTIAL
    from prlp.io import require_folder

    cfg = load_params(params)
    require_folder(outdir, "the store folder (-o)")
    if sensors is None:
        sensors = sensors_beside(bags, cfg.ingest.sensors)
        if sensors is not None:
            typer.echo(f"sensors: {sensors} (give --sensors to choose)", err=True)
    run = ingest_bags(bags, outdir, sensors, cfg.ingest, progress=progress)
    new = [r for r in run.rows if r.status == "ingested" and r.bag_id not in run.reused]
    reused = sum(r.bag_id in run.reused for r in run.rows)
    if new:
        typer.echo(
            f"wrote {outdir / 'tracks'}: {sum(r.tracks for r in new)} tracks from {len(new)} "
            f"new bag(s) ({reused} already ingested); manifest {outdir / 'manifest.parquet'}"
        )
    elif run.quarantined:
        typer.echo(
            f"no bag ingested ({reused} already ingested); the quarantined are recorded in "
            f"{outdir / 'manifest.parquet'}"
        )
    else:
        typer.echo(f"{outdir}: up to date, {reused} bag(s) already ingested; nothing written")
    for path, first in run.duplicates.items():
        typer.echo(f"prlp: skipped {path}: same content as {first}", err=True)
    for row in run.quarantined:
        typer.echo(f"prlp: quarantined: {row.error}", err=True)
    if run.quarantined:
        raise SystemExit(EXIT_PARTIAL)


def synth(
    outdir: Annotated[Path, typer.Option("-o", "--out", help="Output folder for the bags.")],
    scenario: Annotated[
        str, typer.Option("--scenario", help="crossing | yielding | walking_along | mixed.")
    ] = "mixed",
    maneuver: Annotated[
        str | None,
        typer.Option("--maneuver", help="straight | right_turn (default straight; mixed: random)."),
    ] = None,
    from_tracks: Annotated[
        Path | None,
        typer.Option(
            "--from-tracks", help="Replay the scenes of a tracks Parquet file.", dir_okay=False
        ),
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="ros1 | sqlite3 | mcap | all.")] = "mcap",
    count: Annotated[int, typer.Option("--count", min=1, help="Drives (per format).")] = 1,
    seed: Annotated[
        int | None, typer.Option("--seed", help="Random seed (default: params seed).")
    ] = None,
    duration: Annotated[
        float, typer.Option("--duration", min=0.5, help="Drive length (s).")
    ] = 15.0,
    image: Annotated[str, typer.Option("--image", help="jpeg | raw | none.")] = "jpeg",
    camera: Annotated[
        str, typer.Option("--camera", help="vga (640×480, 65°) | kitti (1242×375, 81°).")
    ] = "vga",
    compress: Annotated[
        bool, typer.Option("--compress", help="Compress the bags (lz4 / zstd).")
    ] = False,
    params: ParamsOpt = None,
) -> None:
    """Write synthetic drives (bags + <bag>.truth.parquet) and a sensors.yaml beside them."""
    from prlp.bags.sensors import dump_sensors
    from prlp.bags.write import FORMATS, bag_target
    from prlp.config import load_params
    from prlp.errors import InputError
    from prlp.io import require_folder
    from prlp.sim.camera import CameraSpec
    from prlp.sim.drive import DriveOptions, synthetic_sensors, write_drive

    require_folder(outdir, "the output folder (-o)")
    formats = list(FORMATS) if fmt == "all" else [fmt]
    if any(f not in FORMATS for f in formats):
        raise InputError(f"unknown --format {fmt!r}; expected ros1, sqlite3, mcap or all")
    if image not in ("jpeg", "raw", "none"):
        raise InputError(f"unknown --image {image!r}; expected jpeg, raw or none")
    base_seed = load_params(params).seed if seed is None else seed
    if camera not in ("vga", "kitti"):
        raise InputError(f"unknown --camera {camera!r}; expected vga or kitti")
    spec = CameraSpec.kitti() if camera == "kitti" else CameraSpec()
    options = DriveOptions(image=image, camera=spec, compress=compress)  # type: ignore[arg-type]
    jobs: list[tuple[str, object, int, str | None]] = []
    if from_tracks is not None:
        from prlp.io import read_parquet
        from prlp.schema import validate

        tracks = validate(read_parquet(from_tracks), "tracks", source=from_tracks)
        scenes = sorted(tracks["scene"].astype(str).unique())[:count]
        for i, scene in enumerate(scenes):
            safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene)
            jobs.append((f"replay_{safe}", tracks, base_seed + i, scene))
    else:
        for i in range(count):
            jobs.append((f"{scenario}_{i:03d}", scenario, base_seed + i, None))
    from rich.progress import Progress

    written = []
    with Progress() as bar:
        task = bar.add_task("synth", total=len(jobs) * len(formats))
        for stem, source, drive_seed, scene in jobs:
            for f in formats:
                target = bag_target(outdir, stem, f)  # type: ignore[arg-type]
                bar.update(task, description=f"synth {target.name}")
                written.append(
                    write_drive(
                        target,
                        source,
                        f,
                        drive_seed,
                        duration,  # type: ignore[arg-type]
                        maneuver=maneuver,
                        scene=scene,
                        options=options,
                        overwrite=True,
                    )
                )
                bar.advance(task)
    dump_sensors(synthetic_sensors(options), outdir / "sensors.yaml", header=_SENSORS_HEADER)
    typer.echo(f"wrote {len(written)} bag(s) and {outdir / 'sensors.yaml'}")


@bag_app.command("info")
def info(bag: BagArg) -> None:
    """Topics, message types and counts, duration of a bag.

    Reads the bag's index (metadata, summary, connection records), not its message data: a
    bag whose chunks are damaged still lists here; `prlp ingest` reads every message and
    quarantines it.
    """
    from prlp.bags.reader import bag_id, bag_info

    summary = bag_info(bag)
    typer.echo(
        f"{bag}  format={summary.format}  duration={summary.duration_s:.3f}s  id={bag_id(bag)}"
    )
    width = max(len(t) for t in summary.topics)
    for topic, (msgtype, count) in summary.topics.items():
        typer.echo(f"  {topic:<{width}}  {count:>8}  {msgtype}")


@bag_app.command("ego")
def ego(
    bag: BagArg,
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Write the ego table (Parquet).")
    ] = None,
    sensors: SensorsOpt = None,
) -> None:
    """Ego motion (t, x, y, yaw, speed, yaw_rate) from odometry, or GPS + IMU."""
    from prlp.bags.ego import read_ego_motion
    from prlp.bags.sensors import load_sensors
    from prlp.io import write_parquet

    table = read_ego_motion(bag, load_sensors(sensors) if sensors else None)
    if out is not None:
        write_parquet(table, out)
    dist = float(((table["x"].diff() ** 2 + table["y"].diff() ** 2) ** 0.5).sum())
    typer.echo(
        f"{bag}: {len(table)} ego samples over {table['t'].iloc[-1]:.1f}s, path {dist:.1f} m, "
        f"mean speed {table['speed'].mean():.2f} m/s" + (f"; wrote {out}" if out else "")
    )


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.command("ingest")(ingest)
    app.command("synth")(synth)
    app.add_typer(bag_app, name="bag")
