"""CLI commands for public data: ``prlp import kitti|vci``, ``prlp features``, ``prlp stats``.

Heavy libraries (pandas, statsmodels, matplotlib) are imported inside the commands so that
``prlp --help`` stays instant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from prlp.commands.options import ParamsOpt

__all__ = ["features", "import_app", "register", "stats"]

import_app = typer.Typer(
    help="Import a public dataset as a tracks table (vehicle frame).", no_args_is_help=True
)

TracksOut = Annotated[Path, typer.Option("-o", "--out", help="Output tracks Parquet file.")]


def _echo_tracks(df, out: Path) -> None:  # df: pandas DataFrame (pandas is imported lazily)
    typer.echo(
        f"wrote {out}: {df['track_id'].nunique()} tracks, {len(df)} rows, "
        f"{df['scene'].nunique()} scenes ({df['dataset'].iloc[0]})"
    )


@import_app.command("kitti")
def import_kitti(
    src: Annotated[Path, typer.Argument(help="KITTI tracking folder (label/, calib/, oxts/).")],
    out: TracksOut,
    params: ParamsOpt = None,
) -> None:
    """KITTI tracking pedestrians → tracks in the vehicle (IMU) frame, with OXTS ego motion."""
    from prlp.config import load_params
    from prlp.datasets import load_kitti
    from prlp.io import write_parquet

    cfg = load_params(params)
    df = load_kitti(src, cfg.import_)
    write_parquet(df, out)
    _echo_tracks(df, out)


@import_app.command("vci")
def import_vci(
    src: Annotated[Path, typer.Argument(help="VCI-DUT or VCI-CITR folder (or one clip's CSV).")],
    out: TracksOut,
    dataset: Annotated[
        str | None,
        typer.Option("--dataset", help="vci-dut or vci-citr (default: detected from names)."),
    ] = None,
    params: ParamsOpt = None,
) -> None:
    """VCI drone tracks → tracks seen from every driving vehicle in turn (frontal view)."""
    from prlp.config import load_params
    from prlp.datasets import load_vci
    from prlp.io import write_parquet

    cfg = load_params(params)
    df = load_vci(src, cfg.import_, dataset)
    write_parquet(df, out)
    _echo_tracks(df, out)


def features(
    src: Annotated[Path, typer.Argument(help="Tracks Parquet file.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Output features Parquet file.")],
    params: ParamsOpt = None,
) -> None:
    """Tracks → features: resample, LOWESS-smooth, relative velocity, TTC, interaction rule."""
    from prlp.config import load_params
    from prlp.features import build_features
    from prlp.features.settings import selection_metadata, settings_metadata
    from prlp.io import read_parquet, write_parquet

    cfg = load_params(params)
    tracks = read_parquet(src)
    df, summary = build_features(tracks, cfg.features, source=src)
    s = summary
    selection = selection_metadata(s, cfg.features.interaction.enabled)
    write_parquet(df, out, metadata={**settings_metadata(cfg.features), **selection})
    typer.echo(
        f"wrote {out}: {s.tracks} tracks, {s.rows} rows at {cfg.features.fps} fps "
        f"(from {s.input_tracks} tracks / {s.segments} segments: {s.short_segments} too short, "
        f"{s.no_interaction} without interaction; {s.rows} of {s.rows_before_selection} "
        "rows kept)"
    )
    if s.rows_without_ego:
        typer.echo(
            f"warning: {src}: {s.rows_without_ego} of {s.rows} rows have no ego speed or yaw "
            "rate; models that read ego motion take them as 0 there",
            err=True,
        )


def stats(
    inputs: Annotated[list[Path], typer.Argument(help="Features Parquet file(s).")],
    out_dir: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for stats.json, stats.csv and the PNG.")
    ] = Path("reports/stats"),
    params: ParamsOpt = None,
) -> None:
    """Print the paper's Table I (tracks, points, rate per dataset); save the Fig. 6-like plot."""
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    from prlp.config import load_params
    from prlp.io import read_parquet
    from prlp.report.stats import write_stats
    from prlp.report.summary import PAPER_TABLE_I
    from prlp.schema import validate

    load_params(params)  # validates the file, like every stage
    frames = [validate(read_parquet(p), "features", p) for p in inputs]
    features_df = pd.concat(frames, ignore_index=True)
    files = write_stats(features_df, out_dir, inputs)

    view = Table(title="Table I: details of the data (features tables)")
    for col in ("dataset", "tracks", "points", "rate (fps)", "scenes", "mean track (s)"):
        view.add_column(col, justify="left" if col == "dataset" else "right")
    for name, row in files.table.iterrows():
        view.add_row(
            str(name),
            str(int(row["tracks"])),
            str(int(row["points"])),
            f"{row['rate_fps']:.2f}",
            str(int(row["scenes"])),
            f"{row['mean_track_s']:.1f}",
        )
    for name, ref in PAPER_TABLE_I.items():
        view.add_row(
            f"paper {name}",
            str(ref["tracks"]),
            str(ref["points"]),
            f"{ref['rate_fps']}",
            "",
            "",
            style="dim",
        )
    Console().print(view)
    typer.echo(f"wrote {files.json}, {files.csv}, {files.figure}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(import_app, name="import")
    app.command("features")(features)
    app.command("stats")(stats)
