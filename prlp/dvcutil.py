"""DVC plumbing of the pipeline: data sources, per-dataset dispatch, metrics merge, lineage.

``dvc.yaml`` calls the ``prlp`` CLI for every step of the method and this module
(``python -m prlp.dvcutil <command>``) for the three jobs DVC cannot express itself:

``sources DATASET``
    Validates the **whole** ``params.yaml`` (so a bad key anywhere stops the first stage) and
    links the dataset's source folder to ``data/external/<dataset>``: the public datasets from
    ``$PRLP_SHARED_DATA`` (default ``../shared/data``), the drive bags from ``data/raw``. The
    import stages depend on that link, so ``dvc.lock`` names the same path on every machine
    while DVC still hashes the real files behind it. DVC cannot read environment variables,
    hence a stage that runs every time (it is cheap) and resolves the folder anew.
``import DATASET``
    Turns a dataset's source into its tracks table with the right command (``prlp import kitti``,
    ``prlp import vci --dataset ...`` or ``prlp ingest``), so one ``foreach`` over the
    ``datasets`` list of params.yaml covers every kind of source.
``merge``
    Merges the per-dataset metrics parts (``data/metrics/<dataset>/<step>.json``) into
    ``metrics/<step>.json`` with one top-level key per dataset (the metrics contract). Each
    per-dataset stage owns its part: DVC forbids two stages writing the same file.

Library functions for flows, the registry and tests: :func:`dvc_env`, :func:`run_dvc`,
:func:`read_lock`, :func:`lock_hashes` (lineage of an MLflow run).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prlp.errors import ConfigError, InputError, PRLPError, located
from prlp.paths import REPO_ROOT, shared_data_dir

EXTERNAL = Path("data/external")
"""Folder of the source links, relative to the project directory."""

METRIC_STEPS: tuple[str, ...] = ("trajectory", "clustering", "classifier", "risk")
"""The metrics files of the pipeline, one per step (``metrics/<step>.json``)."""


THREAD_VARS: tuple[str, ...] = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""Thread-count variables pinned for reproducible numerics (the Makefile pins the same)."""


class DvcError(PRLPError):
    """A ``dvc`` command failed; the message ends with the tail of its output."""


@dataclass(frozen=True)
class Source:
    """Where a dataset's raw data lives and which command imports it.

    Attributes:
        adapter: ``kitti`` | ``vci`` | ``bags``.
        folder: Folder under the shared public data, or (``bags``) under the project.
        public: Whether the folder is under the shared public data.
    """

    adapter: str
    folder: str
    public: bool = True


SOURCES: dict[str, Source] = {
    "kitti": Source("kitti", "kitti-tracking"),
    "vci-dut": Source("vci", "vci-dut"),
    "vci-citr": Source("vci", "vci-citr"),
    "bags": Source("bags", "data/raw", public=False),
}
"""The datasets the pipeline knows, by the name used in ``params.yaml`` ``datasets``."""


# --------------------------------------------------------------------------- running dvc


def dvc_env(root: str | Path = REPO_ROOT, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for running ``dvc`` on the project.

    The venv's ``bin`` goes first on ``PATH`` (stage commands run the first ``python``/``prlp``
    on PATH), analytics are off, DVC's site cache stays under ``<root>/.prlp`` and the BLAS/OpenMP
    thread counts are 1 (floating-point sums then do not depend on the core count), unless
    already set.

    Args:
        root: Project directory.
        base: Environment to start from (default: ``os.environ``).

    Returns:
        A new environment mapping.
    """
    env = dict(os.environ if base is None else base)
    env["DVC_NO_ANALYTICS"] = "1"
    env.setdefault("DVC_SITE_CACHE_DIR", str(Path(root).resolve() / ".prlp" / "dvc-site-cache"))
    for var in THREAD_VARS:  # same results on any core count (as `make` does)
        env.setdefault(var, "1")
    venv_bin = str(Path(sys.executable).parent)
    parts = [p for p in env.get("PATH", "").split(os.pathsep) if p and p != venv_bin]
    env["PATH"] = os.pathsep.join([venv_bin, *parts])
    return env


def run_dvc(
    args: Sequence[str],
    cwd: str | Path = REPO_ROOT,
    *,
    check: bool = True,
    timeout: float | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run ``dvc <args>`` with this interpreter's DVC in ``cwd``.

    Args:
        args: DVC arguments, e.g. ``["repro"]``.
        cwd: Project directory.
        check: Raise :class:`DvcError` on a non-zero exit.
        timeout: Seconds before the command is killed.
        env: Environment (default: :func:`dvc_env` of ``cwd``).

    Returns:
        The completed process (text stdout/stderr).

    Raises:
        DvcError: The command failed and ``check`` is true.
    """
    proc = subprocess.run(
        [sys.executable, "-m", "dvc", *args],
        cwd=cwd,
        env=env if env is not None else dvc_env(cwd),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    if check and proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
        raise DvcError(f"`dvc {' '.join(args)}` failed in {cwd} (exit {proc.returncode}):\n{tail}")
    return proc


def read_lock(root: str | Path = REPO_ROOT) -> dict[str, Any]:
    """The stages of ``dvc.lock`` (empty when the pipeline never ran).

    Raises:
        InputError: The lock file is not valid YAML.
    """
    import yaml

    path = Path(root) / "dvc.lock"
    if not path.exists():
        return {}
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(located(path, f"not valid YAML ({exc})")) from exc
    return dict(data.get("stages", {}))


def lock_hashes(
    root: str | Path = REPO_ROOT, kind: str = "outs", stages: Sequence[str] | None = None
) -> dict[str, dict[str, str]]:
    """File hashes recorded in ``dvc.lock``: ``{stage: {path: md5}}``.

    Args:
        root: Project directory.
        kind: ``outs`` or ``deps``.
        stages: Stage names (``features@kitti``); default all.

    Returns:
        The md5 of every output (or dependency) path per stage; directories end in ``.dir``.
    """
    if kind not in ("outs", "deps"):
        raise ValueError(f"kind must be 'outs' or 'deps', got {kind!r}")
    lock = read_lock(root)
    names = sorted(lock) if stages is None else list(stages)
    return {
        name: {entry["path"]: entry.get("md5", "") for entry in lock.get(name, {}).get(kind, [])}
        for name in names
        if name in lock
    }


# --------------------------------------------------------------------------- stage commands


def _load(params_path: Path, root: Path | None = None) -> Any:
    """Validated params; a relative path is read from ``root`` (errors keep naming it as given)."""
    from prlp.config import load_params

    path = Path(params_path)
    if root is not None and not path.is_absolute() and Path(root).resolve() != Path.cwd():
        path = Path(root) / path
    return load_params(path)


def source_dir(dataset: str, root: Path, shared: Path | None = None) -> Path:
    """The real folder holding a dataset's raw data.

    Args:
        dataset: A dataset name of :data:`SOURCES`.
        root: Project directory.
        shared: Shared public data folder (default :func:`prlp.paths.shared_data_dir`).

    Raises:
        ConfigError: Unknown dataset name.
        InputError: The folder does not exist.
    """
    if dataset not in SOURCES:
        known = ", ".join(SOURCES)
        raise ConfigError(f"datasets: unknown dataset {dataset!r} (known: {known})")
    src = SOURCES[dataset]
    base = (shared or shared_data_dir()) if src.public else root
    path = (base / src.folder).resolve()
    if not path.is_dir():
        hint = " (set PRLP_SHARED_DATA)" if src.public else " (run `dvc pull` or add bags)"
        raise InputError(located(path, f"source folder of dataset {dataset!r} not found{hint}"))
    return path


def link_source(dataset: str, params_path: Path, root: Path, marker: Path) -> Path:
    """Validate params.yaml, link ``data/external/<dataset>`` to its source, write a marker.

    Args:
        dataset: Dataset name (must be listed in ``datasets`` of params.yaml).
        params_path: params.yaml.
        root: Project directory.
        marker: JSON file naming the dataset's adapter (the stage's output; constant content,
            it only orders the import stage after this one).

    Returns:
        The link path.

    Raises:
        ConfigError: params.yaml is invalid, or the dataset is unknown or not listed.
        InputError: The source folder does not exist.
    """
    params = _load(params_path, root)
    unknown = [name for name in params.datasets if name not in SOURCES]
    if unknown:
        raise ConfigError(
            located(
                params_path,
                f"datasets: unknown dataset {unknown[0]!r} (known: {', '.join(SOURCES)})",
            )
        )
    if dataset not in params.datasets:
        raise ConfigError(located(params_path, f"datasets: {dataset!r} is not listed"))
    target = source_dir(dataset, root)
    link = root / EXTERNAL / dataset
    link.parent.mkdir(parents=True, exist_ok=True)
    # inside the project the link is relative, so a copied workspace (dvc exp --temp) works
    public = SOURCES[dataset].public
    pointee = str(target) if public else os.path.relpath(target, link.parent)
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == pointee:
            pointee = ""
        elif link.is_symlink() or link.is_file():
            link.unlink()
        else:
            raise InputError(located(link, "is a real folder; expected a link (remove it)"))
    if pointee:
        tmp = link.with_name(f".{link.name}.tmp")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(pointee, target_is_directory=True)
        os.replace(tmp, link)
    from prlp.io import write_json

    src = SOURCES[dataset]
    write_json({"dataset": dataset, "adapter": src.adapter, "source": src.folder}, marker)
    return link


BAG_SUFFIXES: tuple[str, ...] = (".bag", ".mcap", ".sqlite3", ".db3")
"""Bag names under ``data/raw``: ROS 1 files, ROS 2 folders ``STEM.mcap/``, ``STEM.sqlite3/``."""


def find_bags(folder: Path) -> list[Path]:
    """The bags directly under ``folder``, sorted by name (other files are ignored)."""
    return sorted(p for p in folder.iterdir() if p.suffix in BAG_SUFFIXES)


def bag_sensors(folder: Path, configured: str | None) -> Path | None:
    """The sensors file of the bags.

    ``<folder>/sensors.yaml`` (it travels with the bags under DVC, as ``prlp synth`` writes it),
    else ``ingest.sensors`` of params.yaml if that file exists, else None (topics are then found
    by message type).
    """
    if (folder / "sensors.yaml").is_file():
        return folder / "sensors.yaml"
    if configured and Path(configured).is_file():
        return Path(configured)
    return None


def import_command(
    dataset: str,
    src: Path,
    out: Path,
    params_path: Path,
    sensors: str | None = None,
    root: Path = Path("."),
) -> list[str]:
    """The ``prlp`` arguments that turn a dataset's source into ``out``.

    Paths should be relative to the project directory ``root`` (the command's working
    directory): they end up in the outputs (e.g. the bag paths of the ingest manifest), which
    must not depend on where the project sits.

    Args:
        dataset: Dataset name of :data:`SOURCES`.
        src: Its source folder (the ``data/external/<dataset>`` link).
        out: The tracks file (public datasets) or the output folder (bags).
        params_path: params.yaml.
        sensors: ``ingest.sensors`` of params.yaml (bags only).
        root: Project directory the relative paths refer to.

    Raises:
        InputError: No bag to ingest.
    """
    adapter = SOURCES[dataset].adapter
    common = ["--params", str(params_path)]
    if adapter == "kitti":
        return ["import", "kitti", str(src), "-o", str(out), *common]
    if adapter == "vci":
        return ["import", "vci", str(src), "--dataset", dataset, "-o", str(out), *common]
    bags = [src / bag.name for bag in find_bags(root / src)]
    if not bags:
        raise InputError(located(src, f"no bags ({', '.join(BAG_SUFFIXES)}) to ingest"))
    args = ["ingest", *map(str, bags), "-o", str(out), "--no-progress", *common]
    sensors_file = bag_sensors(root / src, sensors)
    if sensors_file is not None and sensors_file.is_relative_to(root / src):
        sensors_file = src / sensors_file.relative_to(root / src)
    return args + (["--sensors", str(sensors_file)] if sensors_file else [])


def import_dataset(dataset: str, params_path: Path, root: Path, out: Path) -> Path:
    """Run the import (or ingest) command of a dataset, writing ``out/tracks.parquet``.

    Args:
        dataset: Dataset name of :data:`SOURCES`.
        params_path: params.yaml (passed on, validated there again).
        root: Project directory.
        out: Output folder (the stage's output); it receives ``tracks.parquet`` and, for bags,
            the ingest manifest.

    Returns:
        ``out``.

    Raises:
        PRLPError: The command failed (its one-line error was already printed on stderr).
    """
    params = _load(params_path, root)
    if dataset not in SOURCES:
        raise ConfigError(f"datasets: unknown dataset {dataset!r} (known: {', '.join(SOURCES)})")
    src = EXTERNAL / dataset
    if not (root / src).exists():
        raise InputError(located(src, "source link missing (run the `sources` stage first)"))
    out = root / out
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{dataset}.", dir=out.parent) as tmp:
        staging = Path(tmp)
        bags = SOURCES[dataset].adapter == "bags"
        target = Path(os.path.relpath(staging if bags else staging / "tracks.parquet", root))
        args = import_command(dataset, src, target, params_path, params.ingest.sensors, root=root)
        proc = subprocess.run([sys.executable, "-m", "prlp.cli", *args], cwd=root, check=False)
        if proc.returncode != 0:
            raise PRLPError(f"`prlp {' '.join(args[:2])}` failed for dataset {dataset!r}")
        for old in out.iterdir():
            if old.is_dir():
                shutil.rmtree(old)
            else:
                old.unlink()
        for produced in sorted(staging.iterdir()):
            os.replace(produced, out / produced.name)
    if not (out / "tracks.parquet").exists():
        raise InputError(located(out, "the import wrote no tracks.parquet"))
    return out


def merge_metrics(
    params_path: Path, parts: Path, out: Path, steps: Sequence[str] = METRIC_STEPS
) -> list[Path]:
    """Merge per-dataset metrics parts into one file per step, keyed by dataset.

    Args:
        params_path: params.yaml (its ``datasets`` list says which parts to merge, in order).
        parts: Folder of the parts, ``<parts>/<dataset>/<step>.json``.
        out: Folder of the merged files, ``<out>/<step>.json``.
        steps: Metrics steps to merge.

    Returns:
        The merged files.

    Raises:
        InputError: A part is missing, or does not hold exactly its dataset's key.
    """
    from prlp.io import read_json, write_json

    datasets = _load(params_path).datasets
    written = []
    for step in steps:
        merged: dict[str, Any] = {}
        for dataset in datasets:
            path = parts / dataset / f"{step}.json"
            data = read_json(path)
            if not isinstance(data, dict) or list(data) != [dataset]:
                keys = list(data) if isinstance(data, dict) else type(data).__name__
                raise InputError(
                    located(path, f"expected the single top-level key {dataset!r}, got {keys}")
                )
            merged[dataset] = data[dataset]
        written.append(write_json(merged, out / f"{step}.json"))
    return written


def _get(data: Any, *keys: Any) -> Any:
    """``data[k1][k2]...`` or None when a key or index is missing."""
    for key in keys:
        in_dict = isinstance(data, dict) and key in data
        in_list = isinstance(data, list) and isinstance(key, int) and 0 <= key < len(data)
        if not (in_dict or in_list):
            return None
        data = data[key]
    return data


def summarize(dataset: str, parts: Path) -> dict[str, Any]:
    """Headline numbers of one dataset, from its metrics parts (scalars only, for DVC tables).

    ``dvc metrics show`` flattens every numeric leaf of every metrics file into a column and
    cannot show lists (confusion matrices, ADE curves), so the contract files are too wide to
    read there. This summary, one file per dataset (one table row each), is what the pipeline
    declares as DVC metrics: ADE/FDE of both models at ``t_pred``, K, method and silhouette of
    the clustering, accuracy of the chosen SVMs, accuracy and Dangerous/Alert miss rates of the
    future risk levels. Missing entries are left out.

    Args:
        dataset: Dataset name.
        parts: Folder of the parts, ``<parts>/<dataset>/<step>.json``.

    Returns:
        A flat mapping of scalars.
    """
    from prlp.io import read_json

    def part(step: str) -> Any:
        path = parts / dataset / f"{step}.json"
        return read_json(path).get(dataset, {}) if path.exists() else {}

    out: dict[str, Any] = {}
    traj = part("trajectory")
    horizons = traj.get("t_pred_study") or []
    if traj.get("t_pred") in horizons:
        i = horizons.index(traj["t_pred"])
        for metric in ("ade", "fde"):
            for model in ("lstm", "cv"):
                out[f"{metric}_{model}"] = _get(traj, metric, model, i)
    clus = part("clustering")
    out["k"] = clus.get("k")
    out["cluster_method"] = clus.get("method")
    out["silhouette"] = _get(clus, "silhouette", clus.get("method"))
    clf = part("classifier")
    for key in ("all", "ttc"):
        out[f"svm_{key}_kernel"] = _get(clf, "best", key)
        out[f"svm_{key}_accuracy"] = _get(clf, key, _get(clf, "best", key), "accuracy")
    risk = part("risk")
    out["risk_accuracy"] = risk.get("accuracy")
    out["dangerous_error"] = _get(risk, "error", "Dangerous")
    out["alert_error"] = _get(risk, "error", "Alert")
    return {k: v for k, v in out.items() if v is not None}


def params_gaps(path: str | Path) -> list[str]:
    """What params.yaml fails to document: every key must be in the file, with a comment.

    DVC tracks only the keys written in params.yaml (a stage declaring a key missing there
    fails), and the file is the documentation of every tunable: each leaf key needs a ``#``
    comment on its line (meaning, unit, the paper's value).

    Args:
        path: The params file.

    Returns:
        One line per gap: ``missing: trajectory.ensemble (default 1)`` for a key the config
        model has but the file lacks, ``no comment: a.b (line N)`` for an undocumented key.
    """
    import re

    import yaml

    from prlp.config import flatten, load_params

    path = Path(path)
    text = path.read_text()
    raw = yaml.safe_load(text) or {}
    present: set[str] = set()

    def walk(prefix: str, node: Any) -> None:
        for key, value in node.items():
            dotted = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, dict) and value:
                walk(dotted, value)
            else:
                present.add(dotted)

    walk("", raw)
    gaps = [
        f"missing: {key} (default {value!r})"
        for key, value in flatten(load_params(path)).items()
        if key not in present and not any(key.startswith(p + ".") for p in present)
    ]
    stack: list[tuple[int, str]] = []
    line_re = re.compile(r"^(\s*)([A-Za-z_][\w-]*):(.*)$")
    for number, line in enumerate(text.splitlines(), start=1):
        match = line_re.match(line)
        if not match:
            continue
        indent, key, rest = len(match.group(1)), match.group(2), match.group(3)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [key])
        value = rest.split("#", 1)[0].strip()
        if value:  # a leaf (scalar or inline list)
            if "#" not in rest:
                gaps.append(f"no comment: {dotted} (line {number})")
        else:
            stack.append((indent, key))
    return gaps


# --------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m prlp.dvcutil", description="DVC plumbing.")
    parser.add_argument("--params", type=Path, default=Path("params.yaml"), help="params file")
    sub = parser.add_subparsers(dest="command", required=True)
    src = sub.add_parser("sources", help="validate params.yaml and link a dataset's source")
    src.add_argument("dataset")
    src.add_argument("-o", "--out", type=Path, required=True, help="marker JSON to write")
    imp = sub.add_parser("import", help="import a dataset into OUT/tracks.parquet")
    imp.add_argument("dataset")
    imp.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    mrg = sub.add_parser("merge", help="merge per-dataset metrics parts")
    mrg.add_argument("parts", type=Path, help="folder of <dataset>/<step>.json parts")
    mrg.add_argument("-o", "--out", type=Path, required=True, help="folder of merged metrics")
    mrg.add_argument("steps", nargs="+", help=f"metrics steps ({', '.join(METRIC_STEPS)})")
    smy = sub.add_parser("summary", help="headline metrics of one dataset (DVC metrics)")
    smy.add_argument("dataset")
    smy.add_argument("parts", type=Path, help="folder of <dataset>/<step>.json parts")
    smy.add_argument("-o", "--out", type=Path, required=True, help="summary JSON to write")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m prlp.dvcutil``; errors are one line on stderr, exit 1."""
    args = _parser().parse_args(argv)
    root = Path.cwd()
    try:
        if args.command == "sources":
            link_source(args.dataset, args.params, root, args.out)
        elif args.command == "import":
            import_dataset(args.dataset, args.params, root, args.out)
        elif args.command == "merge":
            merge_metrics(args.params, args.parts, args.out, args.steps)
        else:
            from prlp.io import write_json

            _load(args.params)
            write_json(summarize(args.dataset, args.parts), args.out)
    except PRLPError as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"prlp: error: {message}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "BAG_SUFFIXES",
    "EXTERNAL",
    "METRIC_STEPS",
    "SOURCES",
    "THREAD_VARS",
    "DvcError",
    "Source",
    "bag_sensors",
    "dvc_env",
    "find_bags",
    "import_command",
    "import_dataset",
    "link_source",
    "lock_hashes",
    "merge_metrics",
    "params_gaps",
    "read_lock",
    "run_dvc",
    "source_dir",
    "summarize",
]
