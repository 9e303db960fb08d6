"""CLI commands of the DVC pipeline's own stages: ``prlp pipeline sources|import|merge|summary``.

``dvc.yaml`` runs every step through the ``prlp`` CLI; these four are the plumbing DVC cannot
express itself (see :mod:`prlp.pipeline`). Each validates the whole params file first, so a bad
key stops the first stage with a one-line error naming the file and the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from prlp.commands.options import ParamsOpt

__all__ = ["app", "register"]

app = typer.Typer(help="Stages of the DVC pipeline (dvc.yaml runs them).", no_args_is_help=True)

Dataset = Annotated[str, typer.Argument(help="Dataset name (one of params.yaml `datasets`).")]
Parts = Annotated[Path, typer.Argument(help="Folder of the <dataset>/<step>.json metrics parts.")]


def _params_path(params: Path | None) -> Path:
    return params if params is not None else Path("params.yaml")


@app.command("sources")
def sources(
    dataset: Dataset,
    out: Annotated[Path, typer.Option("-o", "--out", help="Marker JSON to write.")],
    params: ParamsOpt = None,
) -> None:
    """Validate params.yaml and link data/external/DATASET to the dataset's source."""
    from prlp.config import load_params
    from prlp.pipeline.sources import link_source

    path = _params_path(params)
    link = link_source(dataset, load_params(path), path, Path.cwd(), out)
    typer.echo(f"{link} -> {link.readlink()}")


@app.command("import")
def import_(
    dataset: Dataset,
    out: Annotated[Path, typer.Option("-o", "--out", help="Output folder (tracks.parquet).")],
    params: ParamsOpt = None,
) -> None:
    """Import a dataset's source (public data, or the bags' tracks partitions) as tracks."""
    from prlp.config import load_params
    from prlp.pipeline.sources import check_datasets
    from prlp.pipeline.stages import import_dataset

    path = _params_path(params)
    cfg = load_params(path)
    check_datasets(cfg, path, dataset)
    written = import_dataset(dataset, cfg, Path.cwd(), out)
    typer.echo(f"wrote {written}")


@app.command("merge")
def merge(
    parts: Parts,
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder of the merged metrics.")],
    steps: Annotated[list[str], typer.Argument(help="Metrics steps to merge.")],
    params: ParamsOpt = None,
) -> None:
    """Merge per-dataset metrics parts into metrics/<step>.json, one key per dataset."""
    from prlp.config import load_params
    from prlp.errors import ConfigError
    from prlp.metrics import METRIC_FILES
    from prlp.pipeline.merge import merge_metrics

    unknown = [s for s in steps if s not in METRIC_FILES]
    if unknown:
        raise ConfigError(f"unknown metrics step {unknown[0]!r} (known: {', '.join(METRIC_FILES)})")
    datasets = load_params(_params_path(params)).datasets
    for path in merge_metrics(datasets, parts, out, steps):
        typer.echo(f"wrote {path}")


@app.command("summary")
def summary(
    dataset: Dataset,
    parts: Parts,
    out: Annotated[Path, typer.Option("-o", "--out", help="Summary JSON to write.")],
    params: ParamsOpt = None,
) -> None:
    """Headline scalars of one dataset (the DVC metrics of `dvc metrics show`)."""
    from prlp.config import load_params
    from prlp.pipeline.merge import write_summary

    load_params(_params_path(params))
    typer.echo(f"wrote {write_summary(dataset, parts, out)}")


def register(root: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    root.add_typer(app, name="pipeline")
