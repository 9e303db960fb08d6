"""Typed readers of the metrics files (DESIGN.md, "Metrics files"): one reader per file.

Every pipeline metrics file is a JSON object with one top-level key per dataset; the top-level
keys of each dataset entry hold the **runtime view** (what the gate reads), and further views
sit beside them under ``"views"`` (``{"paper": {...}}``). The readers here are the one place that
knows those layouts; the summary stage, the registry, the gate, the report and the demo read
the metrics through them.

* :func:`read_trajectory` — ``metrics/trajectory.json``: ``t_pred``, ADE/FDE curves per model.
* :func:`read_clustering` — ``metrics/clustering.json``: K, method, silhouettes, levels, naming.
* :func:`read_classifier` — ``metrics/classifier.json``: accuracy per input set and kernel.
* :func:`read_risk` — ``metrics/risk.json``: accuracy, confusion, per-level miss rates.
* :func:`read_speed` — ``metrics/speed/<ds>.json``: measured speeds (untracked side file).

Numbers are checked for type: a string or a boolean where a number belongs is an
:class:`~prlp.errors.InputError` naming the file and the dotted key (never silently a number).
A missing optional number is ``None``. Ranges are not checked here (that is the gate's rule).
With ``lenient=True`` (the promotion gate's reading, :func:`parse_risk`) a value of the wrong
type reads as absent instead (``None``, an empty block): only JSON numbers count, and the gate
rejects absent numbers. A top-level ``"views"`` key (:data:`RESERVED_KEYS`) is no dataset.

(One module on purpose, a little over 400 lines: the whole metrics contract in one place, four
small parsers sharing one set of type checks.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from prlp.errors import InputError, located
from prlp.io import read_json

__all__ = [
    "ALERT",
    "DANGEROUS",
    "METRIC_FILES",
    "RESERVED_KEYS",
    "ClassifierMetrics",
    "ClusteringMetrics",
    "KernelScore",
    "Naming",
    "RiskMetrics",
    "TrajectoryMetrics",
    "headline",
    "parse_risk",
    "read_classifier",
    "read_clustering",
    "read_entry",
    "read_risk",
    "read_speed",
    "read_trajectory",
]

DANGEROUS = "Dangerous"
ALERT = "Alert"

METRIC_FILES: tuple[str, ...] = ("trajectory", "clustering", "classifier", "risk")
"""The metrics files of the pipeline, one per step (``metrics/<step>.json``)."""

RESERVED_KEYS = frozenset({"views"})
"""Top-level keys of a metrics file that are not datasets."""

T = TypeVar("T")


class _Where:
    """A file and a dotted key inside it, for error messages (``lenient``: see module doc)."""

    def __init__(self, path: Path | None, key: str = "", *, lenient: bool = False) -> None:
        self.path, self.key, self.lenient = path, key, lenient

    def __truediv__(self, key: object) -> _Where:
        return _Where(
            self.path, f"{self.key}.{key}" if self.key else str(key), lenient=self.lenient
        )

    def fail(self, problem: str) -> InputError:
        where = f"key '{self.key}': " if self.key else ""
        return InputError(located(self.path, where + problem))


def _number(value: Any, where: _Where) -> float | None:
    """A JSON number as float (None stays None); strings and booleans are errors."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        if where.lenient:
            return None
        raise where.fail(f"expected a number, got {type(value).__name__} {value!r}")
    try:
        return float(value)
    except OverflowError:
        if where.lenient:
            return None
        raise where.fail("a number beyond the float range") from None


def _mapping(value: Any, where: _Where, *, required: bool = True) -> Mapping[str, Any]:
    if value is None and not required:
        return {}
    if not isinstance(value, Mapping):
        if where.lenient:
            return {}
        raise where.fail(f"expected an object, got {type(value).__name__}")
    return value


def _numbers(value: Any, where: _Where) -> tuple[float, ...]:
    if not isinstance(value, list):
        if where.lenient:
            return ()
        raise where.fail(f"expected a list of numbers, got {type(value).__name__}")
    out = []
    for i, item in enumerate(value):
        number = _number(item, where / i)
        out.append(math.nan if number is None else number)
    return tuple(out)


def _required(entry: Mapping[str, Any], key: str, where: _Where) -> float:
    """The number under ``key`` (raises when absent, even when lenient)."""
    value = _number(entry.get(key), where / key)
    if value is None:
        raise (where / key).fail("missing")
    return value


def _views(
    entry: Mapping[str, Any], where: _Where, parse: Callable[[Any, _Where], T]
) -> dict[str, T]:
    """The further views of an entry (``"views": {name: entry}``), each parsed like the entry."""
    block = _mapping(entry.get("views"), where / "views", required=False)
    return {str(name): parse(view, where / "views" / name) for name, view in block.items()}


def _str_or_none(value: Any, where: _Where) -> str | None:
    if value is None or isinstance(value, str):
        return value
    if where.lenient:
        return None
    raise where.fail(f"expected a string, got {type(value).__name__} {value!r}")


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True)
class TrajectoryMetrics:
    """One dataset of ``metrics/trajectory.json`` (one view).

    Attributes:
        t_pred: Prediction horizon of the production model (frames).
        horizons: Horizons of the ADE study (``t_pred_study``); the curves follow them.
        ade: Average displacement error per model (``lstm``, ``cv``, ...) per horizon (m).
        fde: Final displacement error, same layout.
        views: Further views (``paper``) of the same study.
        raw: The entry as read (extra keys: windows, folds, spreads).
    """

    t_pred: int
    horizons: tuple[int, ...]
    ade: dict[str, tuple[float, ...]]
    fde: dict[str, tuple[float, ...]]
    views: dict[str, TrajectoryMetrics] = field(default_factory=dict)
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    def at(self, metric: str, model: str, t_pred: int | None = None) -> float | None:
        """ADE or FDE of a model at a horizon (default ``t_pred``); None when not studied."""
        curves = self.ade if metric == "ade" else self.fde if metric == "fde" else None
        if curves is None:
            raise ValueError(f"metric must be 'ade' or 'fde', got {metric!r}")
        t = self.t_pred if t_pred is None else t_pred
        if model not in curves or t not in self.horizons:
            return None
        return curves[model][self.horizons.index(t)]

    @classmethod
    def parse(cls, entry: Any, where: _Where) -> TrajectoryMetrics:
        """Read one dataset entry (raises :class:`InputError` on a malformed one)."""
        entry = _mapping(entry, where)
        t_pred = _required(entry, "t_pred", where)
        curves: dict[str, dict[str, tuple[float, ...]]] = {}
        for metric in ("ade", "fde"):
            block = _mapping(entry.get(metric), where / metric)
            curves[metric] = {
                str(m): _numbers(v, where / metric / m) for m, v in sorted(block.items())
            }
        lengths = {len(v) for c in curves.values() for v in c.values()}
        study = entry.get("t_pred_study")
        if study is None:
            horizons = tuple(range(1, max(lengths, default=0) + 1))
        else:
            horizons = tuple(int(h) for h in _numbers(study, where / "t_pred_study"))
        if lengths - {len(horizons)}:
            raise where.fail(f"curves of {sorted(lengths)} values for {len(horizons)} horizons")
        views = _views(entry, where, cls.parse)
        return cls(int(t_pred), horizons, curves["ade"], curves["fde"], views, entry)


# --------------------------------------------------------------------------- clustering


@dataclass(frozen=True)
class Naming:
    """Whether the clusters could be named by the semantic rule (``clustering.json[ds].naming``).

    Attributes:
        ok: Every level name is satisfied by some cluster.
        missing: Level names no cluster satisfies.
        rule: The rule, in words.
    """

    ok: bool
    missing: tuple[str, ...] = ()
    rule: str = ""


@dataclass(frozen=True)
class ClusteringMetrics:
    """One dataset of ``metrics/clustering.json``.

    Attributes:
        k: Number of risk levels.
        method: Clustering method chosen (``kpca_kmc`` or ``sc``), if recorded.
        silhouette: Silhouette per method.
        levels: Centroid of each named level (as written: a mapping or a list).
        naming: The naming verdict, None when the file has none (the gate then refuses).
        raw: The entry as read (AIC/BIC curves, ARI ...).
    """

    k: int
    method: str | None
    silhouette: dict[str, float | None]
    levels: dict[str, Any]
    naming: Naming | None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def parse(cls, entry: Any, where: _Where) -> ClusteringMetrics:
        """Read one dataset entry (raises :class:`InputError` on a malformed one)."""
        entry = _mapping(entry, where)
        k = _required(entry, "k", where)
        sil = _mapping(entry.get("silhouette"), where / "silhouette", required=False)
        naming = None
        if entry.get("naming") is not None:
            block = _mapping(entry["naming"], where / "naming")
            ok = block.get("ok")
            if not isinstance(ok, bool):
                raise (where / "naming" / "ok").fail(f"expected true or false, got {ok!r}")
            missing = block.get("missing") or []
            if not isinstance(missing, list) or not all(isinstance(m, str) for m in missing):
                raise (where / "naming" / "missing").fail("expected a list of level names")
            rule = _str_or_none(block.get("rule"), where / "naming" / "rule") or ""
            naming = Naming(ok, tuple(missing), rule)
        return cls(
            k=int(k),
            method=_str_or_none(entry.get("method"), where / "method"),
            silhouette={str(m): _number(v, where / "silhouette" / m) for m, v in sil.items()},
            levels=dict(_mapping(entry.get("levels"), where / "levels", required=False)),
            naming=naming,
            raw=entry,
        )


# --------------------------------------------------------------------------- classifier


@dataclass(frozen=True)
class KernelScore:
    """Cross-validated accuracy of one kernel SVM (its speed lives in the speed file)."""

    accuracy: float | None


INPUT_SETS = ("all", "ttc")


@dataclass(frozen=True)
class ClassifierMetrics:
    """One dataset of ``metrics/classifier.json``.

    Attributes:
        scores: ``{"all"|"ttc": {kernel: KernelScore}}``.
        best: Chosen kernel per input set.
        raw: The entry as read.
    """

    scores: dict[str, dict[str, KernelScore]]
    best: dict[str, str]
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    def accuracy(self, inputs: str = "all", kernel: str | None = None) -> float | None:
        """Accuracy of a kernel (default: the chosen one) on an input set; None if absent."""
        kernel = kernel or self.best.get(inputs)
        score = self.scores.get(inputs, {}).get(kernel or "")
        return None if score is None else score.accuracy

    @classmethod
    def parse(cls, entry: Any, where: _Where) -> ClassifierMetrics:
        """Read one dataset entry (raises :class:`InputError` on a malformed one)."""
        entry = _mapping(entry, where)
        scores: dict[str, dict[str, KernelScore]] = {}
        for inputs in INPUT_SETS:
            block = _mapping(entry.get(inputs), where / inputs, required=False)
            scores[inputs] = {}
            for kernel, value in sorted(block.items()):
                at = where / inputs / kernel
                accuracy = _number(_mapping(value, at).get("accuracy"), at / "accuracy")
                scores[inputs][str(kernel)] = KernelScore(accuracy)
        best_block = _mapping(entry.get("best"), where / "best", required=False)
        best = {}
        for inputs, kernel in best_block.items():
            name = _str_or_none(kernel, where / "best" / inputs)
            if name is not None:
                best[str(inputs)] = name
        return cls(scores, best, entry)


# --------------------------------------------------------------------------- risk


@dataclass(frozen=True)
class RiskMetrics:
    """One dataset of ``metrics/risk.json`` (one view).

    Attributes:
        accuracy: Share of future states whose level was predicted right.
        error: Miss rate per level (share of true states of that level predicted as another).
        false_warning: Share of truly safe states predicted Dangerous or Alert (None: absent).
        labels: Row/column labels of ``confusion``.
        confusion: Confusion counts (rows true, columns predicted).
        views: Further views (``paper``).
        baselines: The baselines scored on the same frames (``cv``, ``persistence``).
        raw: The entry as read (change accuracy, lead times ...).
    """

    accuracy: float | None
    error: dict[str, float | None]
    false_warning: float | None = None
    labels: tuple[str, ...] = ()
    confusion: tuple[tuple[float, ...], ...] = ()
    views: dict[str, RiskMetrics] = field(default_factory=dict)
    baselines: dict[str, RiskMetrics] = field(default_factory=dict)
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def dangerous_error(self) -> float | None:
        """Miss rate of Dangerous states."""
        return self.error.get(DANGEROUS)

    @property
    def alert_error(self) -> float | None:
        """Miss rate of Alert states."""
        return self.error.get(ALERT)

    @classmethod
    def parse(cls, entry: Any, where: _Where) -> RiskMetrics:
        """Read one dataset entry (raises :class:`InputError` on a malformed one)."""
        entry = _mapping(entry, where)
        errors = _mapping(entry.get("error"), where / "error", required=False)
        labels = entry.get("labels") or []
        if not isinstance(labels, list) or not all(isinstance(v, str) for v in labels):
            if not where.lenient:
                raise (where / "labels").fail("expected a list of level names")
            labels = []
        rows = entry.get("confusion") or []
        if not isinstance(rows, list):
            if not where.lenient:
                raise (where / "confusion").fail("expected a list of rows")
            rows = []
        views = _views(entry, where, cls.parse)
        block = _mapping(entry.get("baselines"), where / "baselines", required=False)
        baselines = {str(b): cls.parse(e, where / "baselines" / b) for b, e in block.items()}
        return cls(
            accuracy=_number(entry.get("accuracy"), where / "accuracy"),
            error={str(k): _number(v, where / "error" / k) for k, v in errors.items()},
            false_warning=_number(entry.get("false_warning"), where / "false_warning"),
            labels=tuple(labels),
            confusion=tuple(_numbers(r, where / "confusion" / i) for i, r in enumerate(rows)),
            views=views,
            baselines=baselines,
            raw=entry,
        )


# --------------------------------------------------------------------------- readers


def _datasets(data: Any, where: _Where, parse: Callable[[Any, _Where], T]) -> dict[str, T]:
    """Parse every dataset entry of a metrics object (the top level must be an object)."""
    top = _mapping(data, _Where(where.path))
    return {str(ds): parse(e, where / ds) for ds, e in top.items() if ds not in RESERVED_KEYS}


def _read(path: str | Path, parse: Callable[[Any, _Where], T], lenient: bool) -> dict[str, T]:
    path = Path(path)
    return _datasets(read_json(path), _Where(path, lenient=lenient), parse)


def read_trajectory(path: str | Path, *, lenient: bool = False) -> dict[str, TrajectoryMetrics]:
    """``metrics/trajectory.json`` (or a per-dataset part): ``{dataset: TrajectoryMetrics}``.

    Every ``read_<step>`` reader has this contract.

    Args:
        path: The metrics file.
        lenient: Read values of the wrong type as absent instead of raising (module doc).

    Raises:
        InputError: The file is missing, not JSON, not an object, or (unless lenient) an
            entry is malformed.
    """
    return _read(path, TrajectoryMetrics.parse, lenient)


def read_clustering(path: str | Path, *, lenient: bool = False) -> dict[str, ClusteringMetrics]:
    """``metrics/clustering.json``: ``{dataset: ClusteringMetrics}`` (see read_trajectory)."""
    return _read(path, ClusteringMetrics.parse, lenient)


def read_classifier(path: str | Path, *, lenient: bool = False) -> dict[str, ClassifierMetrics]:
    """``metrics/classifier.json``: ``{dataset: ClassifierMetrics}`` (see read_trajectory)."""
    return _read(path, ClassifierMetrics.parse, lenient)


def read_risk(path: str | Path, *, lenient: bool = False) -> dict[str, RiskMetrics]:
    """``metrics/risk.json``: ``{dataset: RiskMetrics}`` (see read_trajectory)."""
    return _read(path, RiskMetrics.parse, lenient)


def parse_risk(content: Any, *, lenient: bool = False) -> dict[str, RiskMetrics]:
    """The content of ``metrics/risk.json`` already in memory, read as :func:`read_risk` does.

    Args:
        content: ``{dataset: {"accuracy": a, "error": {level: miss rate}, ...}}``.
        lenient: Read values of the wrong type as absent (the gate's reading: a string, a
            boolean or a list is not a number, and an absent number rejects the candidate).

    Raises:
        InputError: ``content`` is not an object, or (unless lenient) an entry is malformed.
    """
    return _datasets(content, _Where(None, lenient=lenient), RiskMetrics.parse)


def parse_clustering(content: Any, *, lenient: bool = False) -> dict[str, ClusteringMetrics]:
    """The content of ``metrics/clustering.json`` already in memory (see :func:`parse_risk`)."""
    return _datasets(content, _Where(None, lenient=lenient), ClusteringMetrics.parse)


_READERS: dict[str, Callable[[str | Path], dict[str, Any]]] = {
    "trajectory": read_trajectory,
    "clustering": read_clustering,
    "classifier": read_classifier,
    "risk": read_risk,
}


def read_entry(folder: str | Path, step: str, dataset: str) -> Any | None:
    """One dataset's entry of ``<folder>/<step>.json`` (merged file or a part); None if absent.

    Args:
        folder: Folder of the metrics file (``metrics`` or ``data/metrics/<dataset>``).
        step: One of :data:`METRIC_FILES`.
        dataset: Dataset name.

    Raises:
        InputError: The file exists but is malformed.
    """
    if step not in _READERS:
        raise ValueError(f"step must be one of {', '.join(METRIC_FILES)}, got {step!r}")
    path = Path(folder) / f"{step}.json"
    return _READERS[step](path).get(dataset) if path.exists() else None


def read_speed(path: str | Path) -> dict[str, Any]:
    """A measured-speed side file (``metrics/speed/<ds>.json``): ``{}`` when absent.

    These numbers (observations or predictions per second) depend on the machine, so they live
    outside the DVC-tracked outputs; nothing compares them run to run.

    Raises:
        InputError: The file exists but is not a JSON object.
    """
    path = Path(path)
    if not path.exists():
        return {}
    return dict(_mapping(read_json(path), _Where(path)))


def headline(folder: str | Path, dataset: str) -> dict[str, Any]:
    """The headline scalars of one dataset (the DVC metrics table row; runtime view).

    ADE/FDE of both models at ``t_pred``, K, method and silhouette of the clustering, accuracy
    of the chosen SVMs, accuracy and Dangerous/Alert miss rates of the future risk levels.
    Missing entries are left out (``dvc metrics show`` cannot show lists or nulls usefully).

    Args:
        folder: Folder of ``<step>.json`` files holding ``dataset`` (merged or parts).
        dataset: Dataset name.

    Returns:
        A flat mapping of scalars, keys sorted as written by :func:`prlp.io.write_json`.
    """
    out: dict[str, Any] = {}
    traj: TrajectoryMetrics | None = read_entry(folder, "trajectory", dataset)
    if traj is not None:
        for metric in ("ade", "fde"):
            for model in ("lstm", "cv"):
                out[f"{metric}_{model}"] = traj.at(metric, model)
    clus: ClusteringMetrics | None = read_entry(folder, "clustering", dataset)
    if clus is not None:
        out["k"] = clus.k
        out["cluster_method"] = clus.method
        out["silhouette"] = clus.silhouette.get(clus.method or "")
    clf: ClassifierMetrics | None = read_entry(folder, "classifier", dataset)
    if clf is not None:
        for inputs in INPUT_SETS:
            out[f"svm_{inputs}_kernel"] = clf.best.get(inputs)
            out[f"svm_{inputs}_accuracy"] = clf.accuracy(inputs)
    risk: RiskMetrics | None = read_entry(folder, "risk", dataset)
    if risk is not None:
        out["risk_accuracy"] = risk.accuracy
        out["dangerous_error"] = risk.dangerous_error
        out["alert_error"] = risk.alert_error
    return {
        k: v
        for k, v in out.items()
        if v is not None and not (isinstance(v, float) and not math.isfinite(v))
    }
