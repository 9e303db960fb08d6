"""CLI commands: ``prlp predict`` (risk of new recordings) and ``prlp demo`` (the main job).

``prlp demo`` runs :func:`flows.demo.run_demo` (the orchestration layer); this module only
parses its options.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

import typer

from prlp.commands.options import ParamsOpt


def register(app: typer.Typer) -> None:
    """Add ``predict`` and ``demo`` to the root app."""
    app.command("predict")(predict)
    app.command("demo")(demo)


def predict(
    source: Annotated[Path, typer.Argument(help="A drive bag, a tracks or a features table.")],
    model: Annotated[
        str, typer.Option("--model", "-m", help="MLflow model URI or a saved predictor folder.")
    ] = "models:/prlp-risk@champion",
    out: Annotated[Path, typer.Option("--out", "-o", help="Risk table (Parquet).")] = Path(
        "risk.parquet"
    ),
    figures: Annotated[
        Path | None, typer.Option(help="Folder for one risk-timeline PNG per pedestrian.")
    ] = None,
    max_figures: Annotated[int, typer.Option(min=1, help="Most timeline figures to draw.")] = 20,
    sensors: Annotated[Path | None, typer.Option(help="Sensors file for a bag.")] = None,
    params_file: ParamsOpt = None,
) -> None:
    """Predict the future risk-level sequence of every pedestrian and frame of SOURCE."""
    from rich.console import Console

    from prlp.bags.sensors import sensors_beside
    from prlp.config import load_params
    from prlp.errors import InputError, located
    from prlp.io import write_parquet
    from prlp.paths import is_bag
    from prlp.predict import input_features, missing_inputs_warning, predict_risk
    from prlp.registry.serving import load_risk_model

    console = Console(stderr=True)
    if figures is not None and figures.exists() and not figures.is_dir():
        raise InputError(located(figures, "is a file, not a folder for the figures (--figures)"))
    params = load_params(params_file)
    if sensors is None and is_bag(source):
        sensors = sensors_beside([source], params.ingest.sensors)
        if sensors is not None:
            console.print(f"sensors: {sensors} (give --sensors to choose)", highlight=False)
    with console.status(f"loading {model}"):
        risk_model = load_risk_model(model, params.mlflow)
    with console.status(f"reading {source}"):
        features, n_tracks = input_features(
            source, params, sensors, risk_model.features, risk_model.ingest
        )
    warning = missing_inputs_warning(risk_model, features)
    if warning:
        console.print(f"[yellow]warning:[/] {source}: {warning}", highlight=False)
    with console.status(f"predicting {len(features)} states of {n_tracks} pedestrians"):
        risk = predict_risk(risk_model, features)
    write_parquet(risk, out)
    console.print(
        f"[green]wrote[/] {out}: {len(risk)} rows "
        f"({risk['track_id'].nunique() if len(risk) else 0} pedestrians)"
    )
    if not len(risk):
        min_obs = getattr(risk_model, "min_obs", "min_obs")
        console.print(
            f"[yellow]warning:[/] {source}: no pedestrian was observed for {min_obs} frames at "
            "the model's rate: nothing to predict",
            highlight=False,
        )
    if len(risk):
        counts = risk[risk["k"] == risk["k"].max()]["level"].value_counts()
        console.print(
            "levels at the last horizon: "
            + ", ".join(f"{name} {count}" for name, count in counts.items())
        )
    if figures is not None and len(risk):
        from prlp.report.timeline import plot_prediction_timeline

        tracks = risk.groupby("track_id").size().sort_values(ascending=False).index[:max_figures]
        for track_id in tracks:
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(track_id))
            plot_prediction_timeline(risk, str(track_id), figures / f"timeline_{safe}.png")
        console.print(f"[green]wrote[/] {len(tracks)} timeline figures to {figures}")


def demo(
    data: Annotated[
        str | None,
        typer.Option(help="Use a public dataset instead of the synthetic fleet: kitti | vci."),
    ] = None,
    path: Annotated[
        Path | None, typer.Argument(help="Folder of the public dataset (with --data).")
    ] = None,
    workdir: Annotated[
        Path, typer.Option(help="Demo workspace (deleted and recreated on every run).")
    ] = Path(".prlp/demo"),
    nights: Annotated[int, typer.Option(min=1, max=2, help="Nights of the fleet (1 or 2).")] = 2,
    history: Annotated[
        int | None,
        typer.Option(min=0, help="Drives of the fleet history (already tracks; default 48)."),
    ] = None,
    bags: Annotated[
        int | None, typer.Option(min=1, help="New drive bags landed each night (default 3).")
    ] = None,
    duration: Annotated[
        float | None, typer.Option(min=2.0, help="Length of each new bag (s; default 20).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the fleet and of the pipeline.")] = 42,
    broken_bag: Annotated[
        bool, typer.Option(help="Add a truncated bag that the ingest must quarantine.")
    ] = True,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", help="Params override KEY=VALUE (YAML value), e.g. trajectory.epochs=2."
        ),
    ] = None,
) -> int:
    """Run the main job end to end: a fleet, two nights of the nightly flow, predict, summary.

    A git + DVC project in WORKDIR; night 1: the fleet history (earlier drives, already
    tracks) plus new drive bags in the landing zone, the nightly Prefect flow (ingest, dvc
    repro, MLflow, the production promotion gate, run report) on embedded stores; night 2: new
    bags, retrain, the gate against the champion; `prlp predict` with the champion; a summary
    of both nights with the commands that open the UIs. With --data PATH: one night on a
    public dataset.

    Exit code: 0 when the demo ran through, whatever the gate decided (a refusal is reported
    with the number that failed); 1 when a stage of the demo failed or an option is invalid
    (one-line error); 2 on a command-line usage error.
    """
    import yaml

    from flows.demo import run_demo
    from prlp.errors import EXIT_ERROR, EXIT_OK, ConfigError

    overrides = {}
    for item in set_ or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        overrides[key.strip()] = yaml.safe_load(value)
    summary = run_demo(
        workdir=workdir,
        data=data,
        data_path=path,
        seed=seed,
        nights=nights,
        history_drives=history,
        bags_per_night=bags,
        bag_s=duration,
        overrides=overrides,
        broken_bag=broken_bag,
    )
    return EXIT_ERROR if summary.failed else EXIT_OK
