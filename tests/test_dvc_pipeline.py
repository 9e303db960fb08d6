"""The DVC pipeline end to end: real ``dvc`` on a slice of the real public data.

One module-scoped project runs ``dvc repro`` once (about a minute); the tests then change
params, check what reruns, read metrics/params/plots through DVC, and feed it bad params.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from dvc_harness import FAST, Project, make_shared_slice, new_project, ran_stages

pytestmark = [pytest.mark.shared_data, pytest.mark.timeout(900)]

DATASETS = FAST["datasets"]
PER_DATASET = ("sources", "import", "features", "train_lstm", "evaluate_lstm")


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory, shared_data: Path) -> Project:
    base = tmp_path_factory.mktemp("dvc")
    shared = make_shared_slice(shared_data, base / "shared")
    proj = new_project(base / "repo", shared)
    out = proj.dvc("repro").stdout
    proj.first_output = out  # type: ignore[attr-defined]
    proj.commit("first run")
    return proj


def test_repro_runs_every_stage_once_per_dataset(project: Project) -> None:
    ran = ran_stages(project.first_output)  # type: ignore[attr-defined]
    expected = {f"{stage}@{ds}" for stage in PER_DATASET for ds in DATASETS}
    assert expected <= ran
    lock = project.lock()
    assert expected <= set(lock)
    for ds in DATASETS:
        assert (project.root / "data" / "interim" / ds / "tracks.parquet").is_file()
        assert (project.root / "data" / "processed" / ds / "features.parquet").is_file()
        link = project.root / "data" / "external" / ds
        assert link.is_symlink()
        assert (
            json.loads((project.root / "data" / "external" / f"{ds}.json").read_text())["dataset"]
            == ds
        )


def test_lock_names_machine_independent_paths(project: Project) -> None:
    text = (project.root / "dvc.lock").read_text()
    assert str(project.root) not in text
    assert "/shared" not in text  # the public data is reached through data/external/<ds>


def test_second_repro_only_reruns_the_source_check(project: Project) -> None:
    out = project.dvc("repro").stdout
    assert ran_stages(out) == {f"sources@{ds}" for ds in DATASETS}
    status = project.dvc("status", "--json").stdout
    changed = json.loads(status)
    assert set(changed) == {f"sources@{ds}" for ds in DATASETS}
    assert all(v == ["always changed"] for v in changed.values())


def test_feature_param_reruns_features_not_imports(project: Project) -> None:
    before = project.lock()
    fps = project.params()["features"]["fps"]
    try:
        project.write_params({"features.fps": fps + 1.5})
        out = project.dvc("repro").stdout
        ran = ran_stages(out)
        assert {f"features@{ds}" for ds in DATASETS} <= ran
        assert not any(name.startswith("import@") for name in ran)
        after = project.lock()
        for ds in DATASETS:
            assert after[f"import@{ds}"] == before[f"import@{ds}"]
            assert after[f"features@{ds}"]["outs"] != before[f"features@{ds}"]["outs"]
    finally:
        project.git("checkout", "--", "params.yaml")
        project.dvc("repro")
    assert project.lock() == before


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"trajectory.no_such_key": 1}, "unknown key 'trajectory.no_such_key'"),
        ({"trajectory.epochs": "many"}, "key 'trajectory.epochs'"),
        ({"risk.clustering.k": 1}, "key 'risk.clustering.k'"),
        ({"datasets": ["kitti", "nuscenes"]}, "unknown dataset 'nuscenes'"),
    ],
    ids=["unknown-key", "wrong-type", "k-below-2", "unknown-dataset"],
)
def test_bad_params_stop_the_first_stage(
    project: Project, override: dict[str, object], message: str
) -> None:
    before = (project.root / "dvc.lock").read_text()
    try:
        project.write_params(override)
        proc = project.dvc("repro", check=False)
        assert proc.returncode != 0
        out = proc.stdout
        assert message in out
        assert "prlp: error: " in out
        assert "failed to reproduce 'sources@" in out
        assert not any(not s.startswith("sources@") for s in ran_stages(out))
    finally:
        project.git("checkout", "--", "params.yaml")
    assert (project.root / "dvc.lock").read_text() == before


def test_params_yaml_of_the_repo_is_valid_for_the_pipeline() -> None:
    from prlp.config import load_params
    from prlp.dvcutil import SOURCES
    from prlp.paths import REPO_ROOT

    params = load_params(REPO_ROOT / "params.yaml")
    assert params.datasets, "params.yaml lists no dataset"
    assert set(params.datasets) <= set(SOURCES)
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    assert all(
        stage.get("foreach") == "${datasets}"
        for name, stage in stages.items()
        if name in PER_DATASET
    )
