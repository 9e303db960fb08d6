"""Folds in worker processes: same results as in one process, in order, errors surface."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from risk_fixtures import small_risk_params
from trajectory_fixtures import synthetic_features

from prlp.config import TrajectoryParams
from prlp.errors import InputError
from prlp.parallel import cgroup_cpus, default_jobs, map_folds
from prlp.risk.evaluation import evaluate_risk
from prlp.risk.levels import discover_levels
from prlp.risk.synthetic import crossing_features
from prlp.trajectory import evaluate_study


def _pid_and_square(value: int) -> tuple[int, int]:
    return os.getpid(), value * value


def _refuse(value: int) -> int:
    if value == 2:
        raise InputError(f"fold {value}: refused")
    return value


def test_map_folds_keeps_the_input_order_and_uses_workers() -> None:
    seen: list[int] = []
    out = map_folds(_pid_and_square, [(i,) for i in range(5)], jobs=2, done=seen.append)
    assert [square for _, square in out] == [0, 1, 4, 9, 16]
    assert seen == [0, 1, 2, 3, 4]
    assert os.getpid() not in {pid for pid, _ in out}  # the work ran in spawned workers
    assert map_folds(_pid_and_square, [(3,)], jobs=1) == [(os.getpid(), 9)]


def test_map_folds_raises_the_tasks_own_error() -> None:
    with pytest.raises(InputError, match="fold 2: refused"):
        map_folds(_refuse, [(i,) for i in range(4)], jobs=2)
    with pytest.raises(ValueError, match="at least 1"):
        map_folds(_refuse, [(1,)], jobs=0)


def test_default_jobs_reads_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PRLP_JOBS", "3")
    assert default_jobs() == 3
    monkeypatch.setenv("PRLP_JOBS", "zero")
    with pytest.raises(ValueError, match="PRLP_JOBS"):
        default_jobs()
    monkeypatch.delenv("PRLP_JOBS")
    assert default_jobs() >= 1


def test_a_container_cpu_quota_caps_the_workers(tmp_path: Path) -> None:
    assert cgroup_cpus(tmp_path) is None  # no cgroup files: no quota
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert cgroup_cpus(tmp_path) is None  # unlimited
    (tmp_path / "cpu.max").write_text("150000 100000\n")
    assert cgroup_cpus(tmp_path) == 2  # 1.5 CPUs round up
    (tmp_path / "cpu.max").unlink()
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("400000\n")
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert cgroup_cpus(tmp_path) == 4  # cgroup v1
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")
    assert cgroup_cpus(tmp_path) is None


def test_the_ade_study_is_identical_in_workers() -> None:
    features = synthetic_features(n_tracks=18, length=26, seed=4, noise=0.01)
    params = TrajectoryParams(
        hidden_size=8, epochs=2, min_steps=0, batch_size=64, t_pred_study=[1, 3], folds=3,
        repeats=2, max_obs=8,
    )  # fmt: skip
    alone = evaluate_study(features, params, seed=5, dataset="s")
    workers = evaluate_study(features, params, seed=5, dataset="s", jobs=2)
    assert json.dumps(alone, sort_keys=True) == json.dumps(workers, sort_keys=True)
    assert len(alone["per_fold"]["ade"]["lstm"][0]["values"]) == 6  # 3 folds x 2 repeats


def test_the_risk_evaluation_is_identical_in_workers() -> None:
    features = crossing_features(48, frames=16, seed=7)
    params = small_risk_params(
        trajectory={"hidden_size": 8, "epochs": 2, "min_steps": 0, "max_obs": 8}
    )
    definition = discover_levels(features, params.risk.clustering, 0).definition("synthetic")
    alone, timeline = evaluate_risk(features, definition, params, "linear", "linear", "lstm")
    workers, timeline_w = evaluate_risk(
        features, definition, params, "linear", "linear", "lstm", jobs=2
    )
    assert json.dumps(alone, sort_keys=True) == json.dumps(workers, sort_keys=True)
    assert timeline.equals(timeline_w)
    assert set(alone["folds"]["model"]["accuracy"]) >= {"mean", "values"}
