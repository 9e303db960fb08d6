"""CLI commands ``prlp risk ...``: discover levels, train SVMs, evaluate, assemble.

Typical pipeline for one dataset ``DS`` (features ``F = data/processed/DS.features.parquet``)::

    prlp risk cluster F -o models/risk/DS/clusters.json --metrics metrics/clustering.json
    prlp risk train F --clusters models/risk/DS/clusters.json -o models/risk/DS
    prlp risk evaluate F --clusters models/risk/DS/clusters.json --classifiers models/risk/DS
    prlp risk assemble --trajectory-model models/trajectory/DS/lstm.pt
        --classifiers models/risk/DS -o models/predictor/DS
    prlp predict F --model models/predictor/DS -o risk.parquet   # the one predict command

(``train`` takes ``--metrics metrics/classifier.json``, ``evaluate`` ``--metrics
metrics/risk.json --plots-dir plots``.) Every command reads only the ``risk`` section of
``--params`` (plus ``seed``, and ``trajectory`` / ``features.ttc_cap_s`` where a trajectory model
is involved). Heavy libraries are imported inside the command functions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from prlp.commands.options import JobsOpt, ParamsOpt, resolve_jobs
from prlp.errors import InputError, located

app = typer.Typer(
    help="Risk levels: cluster states, train SVM classifiers, evaluate future risk sequences.",
    no_args_is_help=True,
)

DatasetOpt = Annotated[
    str | None,
    typer.Option(
        "--dataset", "-d", help="Dataset key (metrics key, row filter); default: the table's."
    ),
]


def _features(path: Path, dataset: str | None) -> tuple[Any, str]:
    """Read and validate a features table; keep one dataset's rows."""
    from prlp.io import read_parquet
    from prlp.schema import validate

    df = validate(read_parquet(path), "features", source=path)
    names = sorted(df["dataset"].astype(str).unique())
    if dataset is None:
        if len(names) != 1:
            raise InputError(located(path, f"holds datasets {names}; choose one with --dataset"))
        dataset = names[0]
    elif dataset in names:
        df = df[df["dataset"] == dataset].reset_index(drop=True)
    else:  # metrics under another dataset's name would be that dataset's in every file
        raise InputError(located(path, f"no rows of dataset {dataset!r} (found {names})"))
    return df, dataset


def _labels_path(clusters: Path) -> Path:
    return clusters.with_name(clusters.stem + ".labels.parquet")


def _one_blas_thread() -> Any:
    """One BLAS/OpenMP thread: on a busy shared machine spinning threads run 10-25× slower."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def _say(message: str) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold]prlp risk[/bold] {message}")


@app.command("cluster")
def cluster(
    features: Annotated[Path, typer.Argument(help="Features table (Parquet).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="clusters.json to write.")],
    dataset: DatasetOpt = None,
    metrics: Annotated[
        Path | None, typer.Option("--metrics", help="metrics/clustering.json to update.")
    ] = None,
    plots_dir: Annotated[
        Path | None, typer.Option("--plots-dir", help="Write Figs. 8–12 here.")
    ] = None,
    reference: Annotated[
        Path | None,
        typer.Option(
            "--reference",
            help="Level definition or clusters.json to align to (Hungarian); default "
            "risk.reference.",
        ),
    ] = None,
    params: ParamsOpt = None,
) -> None:
    """Sweep K for KPCA-KMC and SC, choose K/method, cluster S_all/S_p/S_v/S_TTC, name levels.

    Writes ``clusters.json`` (K, method, AIC/BIC, silhouettes, level centroids) and beside it
    ``<stem>.labels.parquet`` (track_id, frame, cluster ids, ``level``, ``level_ttc``).
    """
    from prlp.config import load_params
    from prlp.io import (
        atomic_path,
        check_updatable,
        file_md5,
        read_json_object,
        update_json,
        write_json,
        write_parquet,
    )
    from prlp.risk.levels import discover_levels

    cfg = load_params(params)
    check_updatable(metrics)  # before the work, not after it
    for target in (output, _labels_path(output)):
        if target.is_dir():  # known before the clustering's minutes
            raise InputError(located(target, "is a directory, not an output file"))
    df, dataset = _features(features, dataset)
    ref = None
    if reference is None and cfg.risk.reference is not None:
        reference = Path(cfg.risk.reference.replace("{dataset}", dataset))
    if reference is not None:
        from prlp.risk.definition import read_definition

        if not Path(reference).exists():
            raise InputError(located(reference, "no such reference level definition"))
        ref = read_definition(read_json_object(reference), reference)
    _say(f"clustering {len(df)} states of {dataset}")
    with _one_blas_thread():
        found = discover_levels(
            df, cfg.risk.clustering, cfg.seed, reference=ref, naming=cfg.risk.naming,
            min_per_cluster=cfg.risk.min_states_per_cluster, group_by=cfg.risk.group_by,
            source=features,
        )  # fmt: skip
    description = found.describe()
    description["dataset"] = dataset
    description["definition"] = found.definition(dataset)
    # both are written before either replaces its file: a failed write leaves the earlier pair;
    # clusters.json records its labels file's md5, so a pair split by a crash between the two
    # renames (or a hand-swapped labels file) is refused by `risk train`, never trained on
    with atomic_path(_labels_path(output)) as labels_tmp, atomic_path(output) as json_tmp:
        write_parquet(found.labels, labels_tmp)
        write_json(description | {"labels_md5": file_md5(labels_tmp)}, json_tmp)
    if metrics is not None:
        update_json(metrics, dataset, description)
    if plots_dir is not None:
        from prlp.report import risk_plots

        risk_plots.clustering_figures(df, found, Path(plots_dir) / dataset)
    sel = found.selection
    sil = found.silhouettes
    _say(
        f"K={sel.k} ({sel.k_reason}); method {sel.method} ({sel.method_reason}); "
        f"silhouettes own-space {sil['own']}"
    )
    ari = found.stability.get("ari", {}).get("mean")
    naming = found.naming
    _say(
        f"levels {found.names['all']}; naming ok={naming['ok']}"
        + (f" (missing {', '.join(naming['missing'])})" if naming["missing"] else "")
        + (f"; stability ARI {ari:.3f}" if ari is not None else "")
    )


@app.command("train")
def train(
    features: Annotated[Path, typer.Argument(help="Features table (Parquet).")],
    clusters: Annotated[
        Path, typer.Option("--clusters", help="clusters.json of `prlp risk cluster`.")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for phi_all/phi_ttc.")],
    dataset: DatasetOpt = None,
    metrics: Annotated[
        Path | None, typer.Option("--metrics", help="metrics/classifier.json to update.")
    ] = None,
    speed: Annotated[
        Path | None,
        typer.Option(
            "--speed",
            help="Untracked speed side file (default with --metrics: metrics/speed/<ds>.json).",
        ),
    ] = None,
    params: ParamsOpt = None,
) -> None:
    """Tables II/III: scene-grouped CV accuracy and speed of each SVM kernel for Φ_all and Φ_ttc.

    Saves the best kernel of each (cheapest within ``accuracy_tolerance`` of the most accurate)
    as ``phi_all.skops``/``phi_ttc.skops`` with JSON sidecars, and ``classifier_study.json``.
    Φ_all gets its warning operating point (``risk.operating_point``: offsets of its vote towards
    Dangerous/Alert, chosen on constant-velocity predictions of the tracks), saved with it.
    Accuracies (mean and per fold) go to ``--metrics``; measured speeds, which vary run to run,
    to the untracked ``--speed`` file so the DVC outputs stay byte-reproducible.
    """
    from dataclasses import asdict

    from prlp.config import load_params
    from prlp.io import check_updatable, read_parquet, update_json, write_json
    from prlp.protocol import scene_groups
    from prlp.risk.naming import STATE_COLUMNS
    from prlp.risk.training import classifier_study, require_levels

    cfg = load_params(params)
    rp = cfg.risk
    df, dataset = _features(features, dataset)
    if speed is None and metrics is not None:  # the pipeline's untracked timing side file
        speed = Path("metrics") / "speed" / f"{dataset}.json"
    check_updatable(metrics, speed)  # before the work, not after it
    labels_path = _labels_path(clusters)
    if not labels_path.exists():
        raise InputError(located(labels_path, "no such labels file (run `prlp risk cluster`)"))
    from prlp.io import file_md5, read_json_object

    content = read_json_object(clusters)  # its mirror_symmetric flag decides the embedding
    paired = content.get("labels_md5")  # absent in files of older versions: not checked
    actual = file_md5(labels_path) if paired is not None else None
    if actual != paired:
        raise InputError(
            located(
                labels_path,
                f"not the labels file {clusters} was written with (md5 {actual}, "
                f"recorded {paired}): run `prlp risk cluster` again",
            )
        )
    labels = read_parquet(labels_path)
    data = df.merge(labels[["track_id", "frame", "level", "level_ttc"]], on=["track_id", "frame"])
    if len(data) != len(df):
        raise InputError(located(clusters, f"labels cover {len(data)} of {len(df)} states"))
    groups = scene_groups(data, rp.group_by)
    n_groups = len(set(groups.tolist()))
    if n_groups < rp.classifier.folds:
        raise InputError(
            located(
                features,
                f"only {n_groups} {rp.group_by}(s) for {rp.classifier.folds} folds "
                "(risk.classifier.folds, risk.group_by)",
            )
        )
    states = data[list(STATE_COLUMNS)].to_numpy(dtype=float)
    # the classifiers embed states as the clustering that labelled them did (prlp.risk.symmetry);
    # a clusters.json without the flag (older files) labelled raw states
    definition = content.get("definition")
    source = definition if isinstance(definition, dict) else content
    mirror = bool(isinstance(source, dict) and source.get("mirror_symmetric", False))
    study: dict[str, Any] = {"best": {}}
    speeds: dict[str, Any] = {}
    for key, x, y, names in (
        ("all", states, data["level"], STATE_COLUMNS),
        ("ttc", states[:, 4:5], data["level_ttc"], ("ttc",)),
    ):
        y_str = y.to_numpy().astype(str)
        require_levels(y_str, rp.min_states_per_cluster, features, f"states ({key} levels)")
        with _one_blas_thread():
            results, best, clf = classifier_study(
                x, y_str, rp.classifier, cfg.seed, tuple(names),
                progress=lambda k, key=key: _say(f"{dataset} Φ_{key}: {k} kernel"),
                groups=groups, repeats=rp.repeats, mirror=mirror,
            )  # fmt: skip
        if key == "all" and rp.operating_point.enabled:
            from prlp.risk.operating_point import calibrate

            with _one_blas_thread():
                point = calibrate(clf, data, y_str, cfg)
            clf.set_operating_point(point)
            study["operating_point"] = point.to_dict()
            _say(f"{dataset} Φ_all operating point: {point.describe()}")
        clf.save(output, f"phi_{key}")
        study[key] = {
            k: {"accuracy": r.accuracy, "folds": r.folds, "n_support": r.n_support}
            for k, r in results.items()
        }
        speeds[key] = {
            k: {n: v for n, v in asdict(r).items() if n.startswith("obs_per_s")}
            for k, r in results.items()
        }
        study["best"][key] = best
        line = ", ".join(f"{k} {r.accuracy:.3f} @ {r.obs_per_s:,.0f}/s" for k, r in results.items())
        _say(f"Φ_{key}: {line}; best {best}")
    study["mirror_symmetric"] = mirror
    study["protocol"] = {
        "group_by": rp.group_by,
        "folds": rp.classifier.folds,
        "repeats": rp.repeats,
        "groups": n_groups,
    }
    # the model folder keeps only deterministic content (timings go to the speed side file)
    chosen = {
        "best": study["best"],
        **{
            key: {k: {"accuracy": v["accuracy"]} for k, v in study[key].items()}
            for key in ("all", "ttc")
        },
    }
    write_json(chosen, Path(output) / "classifier_study.json")
    if metrics is not None:
        update_json(metrics, dataset, study)
    if speed is not None:
        update_json(speed, "classifier", speeds)


@app.command("evaluate")
def evaluate(
    features: Annotated[Path, typer.Argument(help="Features table (Parquet).")],
    clusters: Annotated[
        Path, typer.Option("--clusters", help="clusters.json of `prlp risk cluster`.")
    ],
    classifiers: Annotated[
        Path,
        typer.Option(
            "--classifiers", help="Directory of `prlp risk train` (for the chosen kernels)."
        ),
    ],
    dataset: DatasetOpt = None,
    trajectory: Annotated[
        str | None,
        typer.Option(
            "--trajectory",
            help="served (the --study's choice), lstm (fit per fold) or cv; default "
            "risk.trajectory.",
        ),
    ] = None,
    study: Annotated[
        Path | None,
        typer.Option(
            "--study",
            help="trajectory.json of `prlp trajectory evaluate`: its served model is evaluated.",
            dir_okay=False,
        ),
    ] = None,
    metrics: Annotated[
        Path | None, typer.Option("--metrics", help="metrics/risk.json to update.")
    ] = None,
    plots_dir: Annotated[
        Path | None, typer.Option("--plots-dir", help="Write Figs. 13–14 here.")
    ] = None,
    params: ParamsOpt = None,
    jobs: JobsOpt = None,
) -> None:
    """Scene-grouped, repeated k-fold evaluation of future risk sequences (runtime and paper view).

    In each fold the level definition (aligned to ``--clusters``), the classifiers and the
    trajectory model are fitted on the training scenes only; test states are labelled out of
    sample. Reports accuracy, balanced accuracy, macro-F1, confusion, per-level miss rates,
    level-change accuracy per horizon with bootstrap intervals over scenes, transition recall,
    warning lead time, per-fold spread, and the constant-velocity and persistence baselines.

    The trajectory model scored is the one the platform serves (``risk.trajectory: served``):
    the ``--study``'s choice, LSTM or constant velocity, so the gate judges what is served.
    """
    from prlp.config import load_params
    from prlp.io import check_updatable, read_json_object, update_json
    from prlp.risk.definition import read_definition
    from prlp.risk.evaluation import evaluate_risk
    from prlp.trajectory.audit import served_audit

    cfg = load_params(params)
    check_updatable(metrics)  # before the work, not after it
    df, dataset = _features(features, dataset)
    definition = read_definition(read_json_object(clusters), clusters)
    kernels = read_json_object(Path(classifiers) / "classifier_study.json")
    kind = trajectory or cfg.risk.trajectory
    if kind not in ("served", "lstm", "cv"):
        raise InputError(f"--trajectory must be served, lstm or cv, got {kind!r}")
    if kind == "served":
        if study is None:
            raise InputError(
                "risk.trajectory is 'served': pass --study (the trajectory study's metrics) "
                "or --trajectory lstm|cv"
            )
        kind = served_audit(study, dataset, cfg.trajectory.t_pred)["served"]
    with _one_blas_thread():
        result, timeline = evaluate_risk(
            df, definition, cfg, kernels["best"]["all"], kernels["best"].get("ttc"), kind,
            progress=lambda m: _say(f"{dataset} {m}"), source=features, jobs=resolve_jobs(jobs),
        )  # fmt: skip
    result.setdefault("protocol", {})["population"] = _population(features, len(df))
    if metrics is not None:
        update_json(metrics, dataset, result)
    if plots_dir is not None:
        from prlp.report import risk_plots

        risk_plots.evaluation_figures(result, timeline, Path(plots_dir) / dataset)
    for view, block in (("runtime", result), *result.get("views", {}).items()):
        base = block["baselines"]
        _say(
            f"{dataset} ({view} view): accuracy {block['accuracy']:.3f} (cv "
            f"{base['cv']['accuracy']:.3f}, persistence {base['persistence']['accuracy']:.3f}); "
            f"change frames {block['change_accuracy']}; miss rates {block['error']}"
        )


def _population(features: Path, rows: int) -> dict[str, Any]:
    """What the features table's selection kept; its shares only if they count these rows."""
    from prlp.features.settings import population
    from prlp.io import read_parquet_metadata

    found = population(read_parquet_metadata(features))
    if found.get("rows") != rows:  # another tool's table, or one dataset of a larger table
        return {"rule": found["rule"], "kept_share": None}
    return found


@app.command("assemble")
def assemble(
    classifiers: Annotated[
        Path, typer.Option("--classifiers", help="Directory of `prlp risk train`.")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Predictor directory to write.")],
    trajectory_model: Annotated[
        str, typer.Option("--trajectory-model", help="Trajectory model file (save_model), or `cv`.")
    ] = "cv",
    params: ParamsOpt = None,
) -> None:
    """Compose a trajectory model and Φ_all/Φ_ttc into a saved :class:`RiskPredictor`."""
    from prlp.config import load_params
    from prlp.predictor import RiskPredictor
    from prlp.risk.classifier import LevelClassifier

    cfg = load_params(params)
    if trajectory_model == "cv":
        from prlp.trajectory import ConstantVelocityPredictor

        model: Any = ConstantVelocityPredictor(t_pred=cfg.trajectory.t_pred, fps=cfg.features.fps)
    else:
        from prlp.trajectory import load_model

        model = load_model(trajectory_model)
    phi_ttc = (
        LevelClassifier.load(classifiers, "phi_ttc")
        if (Path(classifiers) / "phi_ttc.skops").exists()
        else None
    )
    predictor = RiskPredictor(
        model,
        LevelClassifier.load(classifiers, "phi_all"),
        phi_ttc,
        min_obs=cfg.trajectory.min_obs,
        max_obs=cfg.trajectory.max_obs,
        ttc_cap_s=cfg.features.ttc_cap_s,
        features=cfg.features,
        ingest=cfg.ingest,
    )
    predictor.save(output)
    _say(f"wrote {output}")
