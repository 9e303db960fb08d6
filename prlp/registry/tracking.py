"""Log one retrain to MLflow: a parent run ``retrain`` and one child run per dataset.

The parent carries what belongs to the whole retrain: the flattened ``params.yaml``, lineage tags
(git commit, ``dvc.lock`` hashes, bag ids, datasets), figures, the data summary, the raw metrics
files and headline metrics per dataset (``<ds>.risk.accuracy`` ...) so retrains compare side by
side in the runs table. Each child (``retrain/<dataset>``, tag ``mlflow.parentRunId``) carries the
full metrics of that dataset: ADE/FDE per prediction horizon (metric steps = horizon T),
silhouettes, classifier accuracies and speeds, end-to-end accuracy, per-level miss rates and the
confusion matrix (as metrics and as a JSON artifact).

All logging goes through ``MlflowClient`` with explicit run ids (thread-safe; no active run), and
every call is retried (:func:`prlp.registry.client.with_retries`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from prlp.config import REFERENCE_DIR, Params, flatten
from prlp.errors import InputError, located
from prlp.registry.client import check_reachable, ensure_experiment, make_client, with_retries
from prlp.registry.run_metrics import dataset_metrics, headline_metrics, read_metrics

if TYPE_CHECKING:
    from mlflow import MlflowClient

_PARAM_VALUE_MAX = 6000
_TAG_VALUE_MAX = 5000


@dataclass(frozen=True)
class Lineage:
    """Where a retrain came from."""

    git_commit: str | None = None
    git_dirty: bool | None = None
    dvc_hashes: dict[str, str] = field(default_factory=dict)
    bag_ids: tuple[str, ...] = ()
    datasets: tuple[str, ...] = ()
    audit_id: str | None = None
    recipe_id: str | None = None

    def tags(self) -> dict[str, str]:
        """MLflow tags (``mlflow.source.git.commit`` is the key the UI shows)."""
        tags = {
            "prlp.datasets": ",".join(self.datasets),
            "prlp.bags.count": str(len(self.bag_ids)),
            "prlp.bags": _cap(",".join(self.bag_ids)),
        }
        if self.git_commit:
            tags["mlflow.source.git.commit"] = self.git_commit
            tags["prlp.git.commit"] = self.git_commit
            tags["prlp.git.dirty"] = str(bool(self.git_dirty)).lower()
        if self.audit_id:
            tags["prlp.audit_id"] = self.audit_id
        if self.recipe_id:
            tags["prlp.recipe_id"] = self.recipe_id
        for key, digest in sorted(self.dvc_hashes.items()):
            tags[_tag_key(f"prlp.dvc.{key}")] = digest
        return tags

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (logged as ``lineage.json``)."""
        return {
            "git_commit": self.git_commit,
            "git_dirty": self.git_dirty,
            "dvc_hashes": dict(sorted(self.dvc_hashes.items())),
            "bag_ids": list(self.bag_ids),
            "datasets": list(self.datasets),
            "audit_id": self.audit_id,
            "recipe_id": self.recipe_id,
        }


@dataclass(frozen=True)
class RetrainRun:
    """Ids of a logged retrain."""

    run_id: str
    children: dict[str, str]
    experiment_id: str


def git_state(repo: Path) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git work tree at ``repo``; ``(None, None)`` outside git."""
    from prlp.pipeline.runner import CommandError, run_git

    try:
        commit = run_git(["rev-parse", "HEAD"], repo, timeout=10).stdout.strip()
        status = run_git(["status", "--porcelain", "--untracked-files=no"], repo, timeout=10).stdout
    except CommandError:
        return None, None
    return commit or None, bool(status.strip())


def _lock_stages(lock: Path) -> dict[str, Any]:
    """The ``stages`` mapping of ``dvc.lock`` (empty when absent; InputError naming the file)."""
    if not lock.exists():
        return {}
    try:
        raw = yaml.safe_load(lock.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(located(lock, f"not valid YAML ({exc})")) from exc
    stages = raw.get("stages") if isinstance(raw, dict) else None
    if not isinstance(stages, dict):
        raise InputError(located(lock, "no 'stages' mapping: not a dvc.lock file"))
    return stages


def dvc_lock_hashes(lock: Path) -> dict[str, str]:
    """Hashes of every stage's dependencies and outputs recorded in ``dvc.lock``.

    Args:
        lock: Path of ``dvc.lock`` (absent → empty mapping).

    Returns:
        ``{"<stage>.<dep|out>.<path>": "<md5 or hash>"}``.

    Raises:
        InputError: The file exists but is not a dvc.lock (invalid YAML, no ``stages``).
    """
    return _stage_hashes(_lock_stages(lock))


def _stage_hashes(stages: Mapping[str, Any]) -> dict[str, str]:
    out: dict[str, str] = {}
    for stage, body in stages.items():
        if not isinstance(body, dict):
            continue
        for kind, key in (("dep", "deps"), ("out", "outs")):
            for entry in body.get(key) or []:
                if not isinstance(entry, dict) or "path" not in entry:
                    continue
                digest = entry.get("md5") or entry.get("hash") or entry.get("etag")
                if digest is None:
                    continue
                if entry.get("hash") == "md5":  # dvc 3 writes "hash: md5" next to "md5: <digest>"
                    digest = entry.get("md5", digest)
                out[f"{stage}.{kind}.{entry['path']}"] = str(digest)
    return out


def audit_id_from_lock(hashes: Mapping[str, str], stage: str = "evaluate") -> str | None:
    """Identifier of the audit set: a digest of the data inputs of the evaluation stage(s).

    ``stage`` and its ``foreach`` instances (``evaluate@kitti``, ... as ``dvc.lock`` names them)
    count. Models change on every retrain; the data the evaluation reads is what makes two
    evaluations comparable, so only dependencies under ``data/`` count, and not the metrics
    under ``data/metrics/`` (the ADE study's output changes with the trajectory settings).
    """
    items = []
    for key, value in hashes.items():
        name, sep, path = key.partition(".dep.")
        if not sep or (name != stage and not name.startswith(f"{stage}@")):
            continue
        if path.startswith("data/") and not path.startswith("data/metrics/"):
            items.append((f"{name}:{path}", value))
    items.sort()
    if not items:
        return None
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()[:16]


def recipe_id_from_lock(
    lock: Path, stage: str = "evaluate", environment: Mapping[str, str] | None = None
) -> str | None:
    """Identifier of the recipe behind an evaluation: every stage's command, code and params.

    A digest of what ``dvc.lock`` records for every stage besides its data: the command, the
    hashes of the dependencies outside ``data/`` and ``models/`` (the code; models and their
    choices are derived from the data by this recipe) and the params values; the
    level-definition files under ``data/reference`` (which the cluster stages read); and
    ``environment``, the versions of the numerical libraries (:func:`numeric_environment`).
    Every stage counts, not only the evaluation: a new clustering command or classifier code
    gives other metrics on the same audit set. Two retrains with the same recipe on the same
    audit set give the same metrics (the pipeline is deterministic); on different audit sets,
    the champion's recipe evaluated on the candidate's audit set *is* the candidate's
    evaluation.

    Returns:
        16 hex digits; None without a lock file or an ``stage`` stage in it.
    """
    return _recipe_id(_lock_stages(lock), stage, environment)


NUMERIC_LIBRARIES = ("numpy", "scipy", "pandas", "scikit-learn", "statsmodels", "torch")
"""The libraries whose version can change a metric (part of the recipe id)."""


def numeric_environment() -> dict[str, str]:
    """Installed versions of :data:`NUMERIC_LIBRARIES` (``absent`` for one not installed)."""
    from importlib import metadata

    versions = {}
    for name in NUMERIC_LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def _recipe_id(
    stages: Mapping[str, Any],
    stage: str = "evaluate",
    environment: Mapping[str, str] | None = None,
) -> str | None:
    bodies = {name: body for name, body in sorted(stages.items()) if isinstance(body, dict)}
    if not any(name == stage or name.startswith(f"{stage}@") for name in bodies):
        return None
    recipe: list[Any] = []
    for name, body in bodies.items():
        code = sorted(
            (str(dep["path"]), str(dep.get("md5") or dep.get("hash")))
            for dep in body.get("deps") or []
            if isinstance(dep, dict)
            and "path" in dep
            and not str(dep["path"]).startswith(("data/", "models/"))
        )
        recipe.append([name, body.get("cmd"), code, body.get("params")])
    recipe.append(["reference", _reference_deps(stages)])
    recipe.append(["environment", dict(sorted((environment or {}).items()))])
    text = json.dumps(recipe, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _reference_deps(stages: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Hashes of the level-definition files any stage reads (``data/reference``, deduplicated).

    The reference is part of the recipe, not of the audit data: the cluster stages read it and
    the evaluation reads their clusters, so a new reference file gives new metrics on the same
    audit set, which the same-recipe rule must not take for a tie.
    """
    found = {
        (str(dep["path"]), str(dep.get("md5") or dep.get("hash")))
        for body in stages.values()
        if isinstance(body, dict)
        for dep in body.get("deps") or []
        if isinstance(dep, dict)
        and "path" in dep
        and (str(dep["path"]) == REFERENCE_DIR or str(dep["path"]).startswith(REFERENCE_DIR + "/"))
    }
    return sorted(found)


def collect_lineage(
    repo: Path,
    bag_ids: Iterable[str] = (),
    datasets: Iterable[str] = (),
    dvc_lock: Path | None = None,
) -> Lineage:
    """Lineage of a retrain from the repository at ``repo`` (git and ``dvc.lock``)."""
    commit, dirty = git_state(repo)
    lock = dvc_lock if dvc_lock is not None else repo / "dvc.lock"
    stages = _lock_stages(lock)  # read once: the hashes and the recipe come from it
    hashes = _stage_hashes(stages)
    return Lineage(
        git_commit=commit,
        git_dirty=dirty,
        dvc_hashes=hashes,
        bag_ids=tuple(sorted(set(bag_ids))),
        datasets=tuple(datasets),
        audit_id=audit_id_from_lock(hashes),
        recipe_id=_recipe_id(stages, environment=numeric_environment()),
    )


def log_retrain(
    params: Params,
    metrics_dir: Path,
    *,
    plots_dir: Path | None = None,
    data_summary: Mapping[str, Any] | Path | None = None,
    lineage: Lineage | None = None,
    repo: Path | None = None,
    bag_ids: Sequence[str] = (),
    client: MlflowClient | None = None,
    run_name: str = "retrain",
    extra_tags: Mapping[str, str] | None = None,
) -> RetrainRun:
    """Log one retrain (parent run + child run per dataset) and return its ids.

    Args:
        params: The validated params (logged flattened).
        metrics_dir: Folder of the DVC metrics files (``trajectory.json`` ...).
        plots_dir: Folder of PNG figures logged under ``figures/`` (None = none).
        data_summary: A mapping or a JSON file describing the data trained on.
        lineage: Lineage to record; default: :func:`collect_lineage` of ``repo``.
        repo: Repository root for git/dvc.lock lineage (default: current directory).
        bag_ids: Drive bags that went into the training data.
        client: MLflow client (default: :func:`prlp.registry.client.make_client`).
        run_name: Name of the parent run.
        extra_tags: More tags for the parent run (e.g. a Prefect flow-run id).

    Returns:
        Parent run id, child run ids by dataset, experiment id.

    Raises:
        InputError: A metrics file or the data summary is malformed.
        RegistryUnavailableError: The tracking server did not answer (nothing is half-logged as a
            finished run: the parent is marked FAILED if logging breaks midway).
    """
    from mlflow.entities import Metric, Param
    from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID, MLFLOW_RUN_NAME

    mp = params.mlflow
    client = client or make_client(mp)
    metrics = read_metrics(metrics_dir)
    datasets = sorted({ds for content in metrics.values() for ds in content}) or list(
        params.datasets
    )
    if lineage is None:
        lineage = collect_lineage(repo or Path.cwd(), bag_ids=bag_ids, datasets=datasets)
    summary = _load_summary(data_summary)
    check_reachable(client, mp)
    experiment_id = ensure_experiment(client, mp.experiment, mp)

    def retry(call: Any, what: str) -> Any:
        return with_retries(call, what, mp, client.tracking_uri)

    tags = {**lineage.tags(), "prlp.kind": "retrain", **(extra_tags or {})}
    parent = retry(
        lambda: client.create_run(experiment_id, run_name=run_name, tags=tags), "create run"
    )
    run_id = parent.info.run_id
    children: dict[str, str] = {}
    try:
        now = int(time.time() * 1000)
        flat = {
            k: _cap(json.dumps(v) if isinstance(v, list | dict) else str(v), _PARAM_VALUE_MAX)
            for k, v in flatten(params).items()
        }
        param_list = [Param(k, v) for k, v in sorted(flat.items())]
        headline = [
            Metric(k, v, now, 0)
            for ds in datasets
            for k, v in sorted(headline_metrics(metrics, ds).items())
        ]
        for start in range(0, max(len(param_list), len(headline)), 100):
            chunk_p, chunk_m = param_list[start : start + 100], headline[start : start + 100]
            retry(
                lambda p=chunk_p, m=chunk_m: client.log_batch(run_id, metrics=m, params=p),
                "log params and metrics",
            )
        with tempfile.TemporaryDirectory(prefix="prlp-retrain-") as tmp:
            staging = Path(tmp)
            (staging / "lineage.json").write_text(json.dumps(lineage.to_dict(), indent=2))
            if summary is not None:
                (staging / "data_summary.json").write_text(json.dumps(summary, indent=2))
            retry(lambda: client.log_artifacts(run_id, str(staging)), "log lineage")
        for stem in metrics:
            path = metrics_dir / f"{stem}.json"
            retry(lambda p=path: client.log_artifact(run_id, str(p), "metrics"), "log metrics")
        if plots_dir is not None and plots_dir.is_dir():
            for png in sorted(plots_dir.rglob("*.png")):
                sub = png.parent.relative_to(plots_dir).as_posix()
                dest = "figures" if sub == "." else f"figures/{sub}"
                retry(lambda p=png, d=dest: client.log_artifact(run_id, str(p), d), "log figure")
        for ds in datasets:
            child = retry(
                lambda ds=ds: client.create_run(
                    experiment_id,
                    run_name=f"{run_name}/{ds}",
                    tags={
                        MLFLOW_PARENT_RUN_ID: run_id,
                        "prlp.dataset": ds,
                        "prlp.kind": "retrain-dataset",
                        MLFLOW_RUN_NAME: f"{run_name}/{ds}",
                        **lineage.tags(),
                    },
                ),
                "create child run",
            )
            cid = child.info.run_id
            children[ds] = cid
            rows = [
                Metric(k, v, now, step)
                for k, values in sorted(dataset_metrics(metrics, ds).items())
                for v, step in values
            ]
            for start in range(0, len(rows), 500):
                chunk = rows[start : start + 500]
                retry(lambda c=chunk, i=cid: client.log_batch(i, metrics=c), "log metrics")
            risk = metrics.get("risk", {}).get(ds)
            if risk and "confusion" in risk:
                confusion = {"labels": risk.get("labels"), "confusion": risk["confusion"]}
                retry(
                    lambda c=confusion, i=cid: client.log_dict(i, c, "confusion.json"),
                    "log confusion matrix",
                )
            retry(lambda i=cid: client.set_terminated(i, "FINISHED"), "finish child run")
        retry(lambda: client.set_tag(run_id, "prlp.children", json.dumps(children)), "tag run")
        retry(lambda: client.set_terminated(run_id, "FINISHED"), "finish run")
    except BaseException:
        for rid in [*children.values(), run_id]:
            with contextlib.suppress(Exception):  # the server may be what failed
                client.set_terminated(rid, "FAILED")
        raise
    return RetrainRun(run_id=run_id, children=children, experiment_id=experiment_id)


def _load_summary(data_summary: Mapping[str, Any] | Path | None) -> Any:
    if data_summary is None or isinstance(data_summary, Mapping):
        return dict(data_summary) if data_summary is not None else None
    path = Path(data_summary)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(located(path, f"data summary is not readable JSON ({exc})")) from exc


def tag_safe(text: str) -> str:
    """``text`` with the characters MLflow refuses in a tag key replaced by ``_``."""
    return re.sub(r"[^0-9a-zA-Z_\-./ ]+", "_", text)


def _tag_key(key: str) -> str:
    key = tag_safe(key)
    return key if len(key) <= 250 else key[:233] + "~" + hashlib.sha1(key.encode()).hexdigest()[:16]


def _cap(text: str, limit: int = _TAG_VALUE_MAX) -> str:
    return text if len(text) <= limit else text[: limit - 14] + f"…(+{len(text) - limit + 14})"
