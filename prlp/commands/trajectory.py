"""CLI commands: ``prlp trajectory evaluate`` (the ADE/FDE study) and ``prlp trajectory train``.

Heavy imports (pandas, torch) happen inside the commands so that ``prlp --help`` stays instant.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    import pandas as pd

    from prlp.config import Params

app = typer.Typer(
    help="Pedestrian trajectory prediction (LSTM, constant velocity).", no_args_is_help=True
)

Features = Annotated[Path, typer.Argument(help="Features table (Parquet, prlp.schema.FEATURES).")]
ParamsFile = Annotated[
    Path | None, typer.Option("--params", help="params.yaml (default ./params.yaml).")
]


def _load(
    features: Path, params_path: Path | None, dataset: str | None = None
) -> tuple[Params, pd.DataFrame]:
    """Params and the validated features table (only ``dataset``'s rows when it holds several)."""
    from prlp.config import load_params
    from prlp.errors import InputError, located
    from prlp.io import read_parquet
    from prlp.schema import validate

    params = load_params(params_path)
    if not features.exists():
        raise InputError(located(features, "no such features file"))
    table = validate(read_parquet(features), "features", features)
    names = set(table["dataset"])
    if dataset is not None and len(names) > 1:
        if dataset not in names:
            raise InputError(
                located(features, f"no rows of dataset {dataset!r} (has {sorted(names)})")
            )
        table = table[table["dataset"] == dataset].reset_index(drop=True)
    return params, table


@app.command()
def evaluate(
    features: Features,
    dataset: Annotated[str, typer.Option("--dataset", help="Dataset name: the metrics key.")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Metrics JSON (one key per dataset).")
    ] = Path("metrics/trajectory.json"),
    plots_dir: Annotated[
        Path, typer.Option("--plots-dir", help="Folder of the ADE plot (CSV + PNG).")
    ] = Path("plots"),
    params_path: ParamsFile = None,
) -> None:
    """Cross-validated ADE/FDE of the LSTM and constant velocity for T_pred = 1..8 (Fig. 7)."""
    from rich.console import Console

    from prlp.io import update_json
    from prlp.trajectory import evaluate_study
    from prlp.trajectory.plots import write_plot_csv, write_plot_png

    console = Console(stderr=True)
    params, table = _load(features, params_path, dataset)
    start = time.perf_counter()
    with console.status(f"{dataset}: cross-validating") as status:
        result = evaluate_study(
            table, params.trajectory, params.seed, dataset, progress=lambda m: status.update(m)
        )
    update_json(output, dataset, result)
    write_plot_csv(result, plots_dir / f"trajectory_{dataset}.csv")
    write_plot_png(result, dataset, plots_dir / f"trajectory_{dataset}.png")
    horizons = result["t_pred_study"]
    k = horizons.index(result["t_pred"]) if result["t_pred"] in horizons else len(horizons) - 1
    console.print(
        f"{dataset}: ADE at T_pred={horizons[k]}: LSTM {result['ade']['lstm'][k]:.3f} m, "
        f"constant velocity {result['ade']['cv'][k]:.3f} m ({time.perf_counter() - start:.0f} s)"
        f" → {output}"
    )


@app.command()
def train(
    features: Features,
    output: Annotated[Path, typer.Option("-o", "--output", help="Model file (torch).")] = Path(
        "models/trajectory.pt"
    ),
    t_pred: Annotated[
        int | None, typer.Option("--t-pred", help="Horizon in frames (default: params t_pred).")
    ] = None,
    params_path: ParamsFile = None,
) -> None:
    """Train the production LSTM on every window of FEATURES (deterministic for a seed)."""
    from rich.console import Console

    from prlp.trajectory import fit_lstm, save_model

    params, table = _load(features, params_path)
    model = fit_lstm(table, params.trajectory, params.seed, t_pred=t_pred, progress=True)
    save_model(model, output)
    Console(stderr=True).print(f"trained {model!r} → {output}")
