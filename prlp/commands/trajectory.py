"""CLI commands: ``prlp trajectory evaluate`` (the ADE/FDE study) and ``prlp trajectory train``.

Heavy imports (pandas, torch) happen inside the commands so that ``prlp --help`` stays instant.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from prlp.commands.options import JobsOpt, ParamsOpt, resolve_jobs

if TYPE_CHECKING:
    import pandas as pd

    from prlp.config import Params

app = typer.Typer(
    help="Pedestrian trajectory prediction (LSTM, constant velocity).", no_args_is_help=True
)

Features = Annotated[Path, typer.Argument(help="Features table (Parquet, prlp.schema.FEATURES).")]
Pool = Annotated[
    list[Path] | None,
    typer.Option(
        "--pool",
        help="Features of another dataset to add to every training set (pooled training; "
        "repeatable). Never scored.",
    ),
]
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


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
    if dataset is not None:  # metrics under another dataset's name would be that dataset's
        if dataset not in names:
            raise InputError(
                located(features, f"no rows of dataset {dataset!r} (has {sorted(names)})")
            )
        table = table[table["dataset"] == dataset].reset_index(drop=True)
    return params, table


def _pool(paths: list[Path] | None) -> pd.DataFrame | None:
    """The validated features tables of ``--pool``, concatenated (None when not given)."""
    if not paths:
        return None
    import pandas as pd

    from prlp.errors import InputError, located
    from prlp.io import read_parquet
    from prlp.schema import validate

    tables = []
    for path in paths:
        if not path.exists():
            raise InputError(located(path, "no such features file (--pool)"))
        tables.append(validate(read_parquet(path), "features", path))
    return pd.concat(tables, ignore_index=True)


def _safe_dataset(dataset: str) -> str:
    """The dataset name, refused unless it is a plain file-name token (it names output files)."""
    from prlp.errors import InputError

    if not _SAFE_NAME.match(dataset) or ".." in dataset:
        raise InputError(f"--dataset {dataset!r}: use letters, digits, '.', '_' and '-' only")
    return dataset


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
    speed: Annotated[
        Path | None,
        typer.Option(
            "--speed", help="Untracked timing side file (default metrics/speed/<dataset>.json)."
        ),
    ] = None,
    pool: Pool = None,
    params_path: ParamsOpt = None,
    jobs: JobsOpt = None,
) -> None:
    """Scene-grouped, repeated CV of ADE/FDE (LSTM vs constant velocity, T_pred = 1..8, Fig. 7).

    The top level of the metrics entry is the runtime view (causal inputs), the paper view
    (whole-track LOWESS inputs) sits under ``views.paper``; ``served`` names the trajectory model
    the audit folds favour (``lstm`` only if it beats constant velocity). Wall and CPU time of the
    study go to the untracked ``--speed`` file, so the metrics stay byte-reproducible.
    """
    from rich.console import Console

    from prlp.io import check_updatable, update_json
    from prlp.parallel import worker_cpu_seconds
    from prlp.trajectory import evaluate_study
    from prlp.trajectory.plots import write_plot_csv, write_plot_png

    dataset = _safe_dataset(dataset)
    console = Console(stderr=True)
    params, table = _load(features, params_path, dataset)
    speed = speed if speed is not None else Path("metrics") / "speed" / f"{dataset}.json"
    check_updatable(output, speed)  # before the study's minutes, not after them
    start, cpu = time.perf_counter(), time.process_time() + worker_cpu_seconds()
    with console.status(f"{dataset}: cross-validating") as status:
        result = evaluate_study(
            table,
            params.trajectory,
            params.seed,
            dataset,
            progress=lambda m: status.update(m),
            source=features,
            pool=_pool(pool),
            jobs=resolve_jobs(jobs),
        )
    wall = time.perf_counter() - start
    cpu = time.process_time() + worker_cpu_seconds() - cpu  # this process and its workers
    update_json(output, dataset, result)
    write_plot_csv(result, plots_dir / f"trajectory_{dataset}.csv")
    write_plot_png(result, dataset, plots_dir / f"trajectory_{dataset}.png")
    update_json(speed, "trajectory", {"study_wall_s": wall, "study_cpu_s": cpu})
    horizons = result["t_pred_study"]
    k = horizons.index(result["t_pred"]) if result["t_pred"] in horizons else len(horizons) - 1
    ratio = result.get("ratio_at_t_pred") or {}
    spread = (
        f" (per fold LSTM/CV {ratio['mean']:.3f} ± {ratio['std']:.3f})"
        if ratio.get("mean") is not None
        else ""
    )
    paper = result.get("views", {}).get("paper")
    paper_line = (
        f"; paper view: LSTM {paper['ade']['lstm'][k]:.3f} m, CV {paper['ade']['cv'][k]:.3f} m"
        if paper
        else ""
    )
    console.print(
        f"{dataset}: runtime view, ADE at T_pred={horizons[k]}: LSTM "
        f"{result['ade']['lstm'][k]:.3f} m, constant velocity {result['ade']['cv'][k]:.3f} m"
        f"{spread}{paper_line}; served: {result['served']} ({wall:.0f} s wall, {cpu:.0f} s CPU)"
        f" → {output}"
    )


@app.command()
def train(
    features: Features,
    output: Annotated[Path, typer.Option("-o", "--output", help="Model file (torch).")] = Path(
        "models/trajectory.pt"
    ),
    t_pred: Annotated[
        int | None,
        typer.Option("--t-pred", min=1, help="Horizon in frames (default: params t_pred)."),
    ] = None,
    study: Annotated[
        Path | None,
        typer.Option(
            "--study",
            help="trajectory.json of `prlp trajectory evaluate`: serve what its audit chose.",
        ),
    ] = None,
    dataset: Annotated[
        str | None, typer.Option("--dataset", help="The study's dataset key (default: its only).")
    ] = None,
    pool: Pool = None,
    params_path: ParamsOpt = None,
) -> None:
    """Write the served trajectory model of FEATURES (deterministic for a seed).

    With ``--study``, the model is the one the study's runtime-view audit folds chose: the LSTM,
    trained on every window of FEATURES, or constant velocity when the LSTM did not beat it
    (the file then holds no network). Without it, the LSTM is trained and recorded as unaudited.
    """
    from rich.console import Console

    from prlp.trajectory import ConstantVelocityPredictor, fit_lstm, save_model

    console = Console(stderr=True)
    params, table = _load(features, params_path, dataset)
    tp = params.trajectory
    horizon = tp.t_pred if t_pred is None else t_pred
    from prlp.trajectory.audit import served_audit

    audit = served_audit(study, dataset, horizon) if study is not None else None
    model: Any
    if audit is not None and audit["served"] == "cv":
        from prlp.history import infer_fps
        from prlp.trajectory.windows import input_columns

        model = ConstantVelocityPredictor(horizon, infer_fps(table), input_columns(False))
    else:
        extra = _pool(pool)
        if extra is not None:
            import pandas as pd

            table = pd.concat([table, extra], ignore_index=True)
        model = fit_lstm(table, tp, params.seed, t_pred=horizon, progress=True, source=features)
        if audit is None:
            console.print("no --study given: the LSTM is recorded as unaudited")
    save_model(model, output, audit)
    console.print(f"served {'cv' if audit and audit['served'] == 'cv' else 'lstm'}: {model!r}")
    console.print(f"→ {output}")
