"""Typed entries of the metrics files, one per pipeline step, each with its parser."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from prlp.metrics._checks import (
    _mapping,
    _number,
    _numbers,
    _required,
    _str_or_none,
    _views,
    _Where,
)

DANGEROUS = "Dangerous"
ALERT = "Alert"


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

    def names_confirmed(self) -> bool | None:
        """Whether the entry confirms the four level names (None: no naming verdict).

        True only when the verdict ``naming.ok`` is true, ``naming.missing`` is empty, ``k`` is
        4 and ``levels`` names all four levels, each on its own cluster: a verdict that
        contradicts its own entry does not pass. The gate refuses unless this is True, and the
        reports say so with the same rule.
        """
        if self.naming is None:
            return None
        from prlp import LEVELS

        clusters = [
            level.get("cluster") if isinstance(level, Mapping) else None
            for name, level in self.levels.items()
            if name in LEVELS
        ]
        distinct = (
            len(clusters) == len(LEVELS)
            and all(isinstance(c, int) and not isinstance(c, bool) for c in clusters)
            and len(set(clusters)) == len(LEVELS)
        )
        return (
            self.naming.ok
            and not self.naming.missing
            and self.k == len(LEVELS)
            and set(LEVELS) <= set(self.levels)
            and distinct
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
