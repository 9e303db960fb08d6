"""The DVC pipeline end to end: the real ``dvc`` on a slice of the real public data.

One module-scoped project (a temporary git repository holding the repository's dvc.yaml,
params.yaml and code, reading two KITTI sequences and one VCI-DUT clip) runs ``dvc repro`` once;
the tests then rerun it, change params with ``dvc exp run -S``, read metrics/params/plots
through DVC, push and pull through the default remote, and feed it bad params.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from dvc_harness import FAST, Project, make_shared_slice, new_project, ran_stages

from prlp.metrics import METRIC_FILES as METRIC_STEPS

pytestmark = [pytest.mark.shared_data, pytest.mark.slow, pytest.mark.timeout(1200)]

DATASETS: list[str] = FAST["datasets"]
PER_DATASET = (
    "sources",
    "import",
    "features",
    "train_lstm",
    "evaluate_lstm",
    "cluster",
    "train_svm",
    "evaluate",
    "assemble",
    "summary",
)
ALL_STAGES = {f"{stage}@{ds}" for stage in PER_DATASET for ds in DATASETS} | {"metrics"}
SOURCES = {f"sources@{ds}" for ds in DATASETS}


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory, shared_data: Path) -> Project:
    base = tmp_path_factory.mktemp("dvc")
    shared = make_shared_slice(shared_data, base / "shared")
    proj = new_project(base / "repo", shared)
    proj.first_output = proj.dvc("repro").stdout  # type: ignore[attr-defined]
    proj.commit("first run")
    return proj


def restore(project: Project) -> None:
    """Back to the committed first run: params, lock and metrics from git, outputs from cache."""
    project.git("reset", "-q", "--hard")
    project.dvc("checkout", "--force")


def metrics(project: Project, step: str) -> dict:
    return json.loads((project.root / "metrics" / f"{step}.json").read_text())


def test_repro_runs_every_stage_once_per_dataset(project: Project) -> None:
    assert ran_stages(project.first_output) == ALL_STAGES  # type: ignore[attr-defined]
    assert set(project.lock()) == ALL_STAGES
    for ds in DATASETS:
        assert (project.root / "data" / "external" / ds).is_symlink()
        assert (project.root / "data" / "interim" / ds / "tracks.parquet").is_file()
        assert (project.root / "data" / "processed" / ds / "features.parquet").is_file()
        assert (project.root / "models" / ds / "predictor" / "predictor.json").is_file()


def test_metrics_files_have_one_key_per_dataset(project: Project) -> None:
    for step in METRIC_STEPS:
        assert list(metrics(project, step)) == DATASETS, step
    traj = metrics(project, "trajectory")["kitti"]
    assert len(traj["ade"]["lstm"]) == len(FAST["trajectory.t_pred_study"])
    risk = metrics(project, "risk")["vci-dut"]
    assert 0.0 <= risk["accuracy"] <= 1.0
    # the scored population: the features stage's hindsight selection, with its share
    population = risk["protocol"]["population"]
    assert 0.0 < population["kept_share"] < 1.0 and "whole track" in population["rule"]


def test_lock_names_machine_independent_paths(project: Project) -> None:
    text = (project.root / "dvc.lock").read_text()
    assert str(project.root) not in text
    assert str(project.root.parent / "shared") not in text  # reached through data/external/<ds>


def test_second_repro_only_reruns_the_source_check(project: Project) -> None:
    out = project.dvc("repro").stdout
    assert ran_stages(out) == SOURCES
    changed = json.loads(project.dvc("status", "--json", merge=False).stdout)
    assert changed == {key: ["always changed"] for key in SOURCES}
    assert project.git("status", "--porcelain").strip() == ""  # outputs byte-identical


def test_a_changed_reference_definition_makes_the_cluster_stages_stale(project: Project) -> None:
    """risk.reference names a file under data/reference, a dep of every cluster stage."""
    note = project.root / "data" / "reference" / "kitti.json"
    note.write_text("{}\n")
    try:
        changed = json.loads(project.dvc("status", "--json", merge=False).stdout)
        stale = {key for key, why in changed.items() if key not in SOURCES}
        assert {f"cluster@{ds}" for ds in DATASETS} <= stale
        assert "data/reference" in json.dumps(changed[f"cluster@{DATASETS[0]}"])
    finally:
        note.unlink()
    changed = json.loads(project.dvc("status", "--json", merge=False).stdout)
    assert set(changed) <= SOURCES


def test_forced_repro_rewrites_every_output_byte_identical(project: Project) -> None:
    """Determinism end to end: every stage really runs again on the same inputs (``--force``:
    a plain second repro skips them all, so it could not see a nondeterministic stage), and
    the lock and every git-tracked output (metrics, plots data) come out the same."""
    lock_before = (project.root / "dvc.lock").read_text()
    out = project.dvc("repro", "--force").stdout
    assert ran_stages(out) == ALL_STAGES
    assert (project.root / "dvc.lock").read_text() == lock_before
    assert project.git("status", "--porcelain").strip() == ""


def test_metrics_show_and_plots_show_json(project: Project) -> None:
    table = project.dvc("metrics", "show").stdout
    header, *rows = [line for line in table.splitlines() if line.strip()]
    assert header.split()[:1] == ["Path"]
    assert {"ade_lstm", "ade_cv", "k", "risk_accuracy", "dangerous_error"} <= set(header.split())
    assert [row.split()[0] for row in rows] == [f"metrics/summary/{ds}.json" for ds in DATASETS]
    assert "failed" not in table.lower()
    plots = json.loads(project.dvc("plots", "show", "--json", merge=False).stdout)["data"]
    for ds in DATASETS:
        ade = plots[f"plots/trajectory_{ds}.csv"]
        assert ade and ade[0]["type"] == "vega"
        values = ade[0]["content"]["data"]["values"]
        assert {"t_pred", "ade_lstm", "ade_cv"} <= set(values[0])
        assert ade[0]["content"]["transform"][0]["fold"] == ["ade_lstm", "ade_cv"]
        assert len(values) >= len(FAST["trajectory.t_pred_study"])
        assert plots[f"plots/trajectory_{ds}.png"][0]["type"] == "image"
        assert any(p.startswith(f"plots/clustering/{ds}/") for p in plots)
        assert any(p.startswith(f"plots/risk/{ds}/") for p in plots)


def test_exp_run_reruns_only_the_stages_of_the_changed_param(project: Project) -> None:
    before = {step: metrics(project, step) for step in METRIC_STEPS}
    lock_before = project.lock()
    epochs = project.params()["trajectory"]["epochs"]
    try:
        out = project.dvc("exp", "run", "-S", f"trajectory.epochs={epochs + 2}").stdout
        rerun = {"train_lstm", "evaluate_lstm", "evaluate", "assemble", "summary"}
        expected = SOURCES | {f"{s}@{ds}" for s in rerun for ds in DATASETS} | {"metrics"}
        assert ran_stages(out) == expected
        lock = project.lock()
        for stage in ("import", "features", "cluster", "train_svm"):
            for ds in DATASETS:
                assert lock[f"{stage}@{ds}"] == lock_before[f"{stage}@{ds}"]
        after = {step: metrics(project, step) for step in METRIC_STEPS}
        assert after["clustering"] == before["clustering"]
        for ds in DATASETS:
            new, old = after["trajectory"][ds]["ade"], before["trajectory"][ds]["ade"]
            assert new["cv"] == old["cv"]  # the baseline does not train
            assert new["lstm"] != old["lstm"]
        diff = project.dvc("params", "diff").stdout
        assert diff.split()[:4] == ["Path", "Param", "HEAD", "workspace"]
        assert f"trajectory.epochs  {epochs}" in diff and str(epochs + 2) in diff
        mdiff = project.dvc("metrics", "diff").stdout
        assert "ade_lstm" in mdiff and "Change" in mdiff.splitlines()[0]
        assert "cluster_method" not in mdiff  # unchanged metrics are not listed
    finally:
        restore(project)
    assert project.lock() == lock_before


def test_push_then_pull_into_a_fresh_clone_needs_no_rerun(project: Project) -> None:
    project.dvc("push")
    clone = Project(project.root.parent / "clone", project.env)
    project.run("git", "clone", "-q", str(project.root), str(clone.root))
    clone.dvc("pull")
    assert (clone.root / "models" / "kitti" / "trajectory.pt").is_file()
    out = clone.dvc("repro").stdout
    assert ran_stages(out) == SOURCES
    assert clone.lock() == project.lock()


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
        assert message in proc.stdout
        assert "prlp: error: params.yaml: " in proc.stdout
        assert "failed to reproduce 'sources@" in proc.stdout
        ran = ran_stages(proc.stdout)
        assert len(ran) == 1 and ran <= {"sources@kitti", "sources@nuscenes"}
    finally:
        project.git("checkout", "--", "params.yaml")
    assert (project.root / "dvc.lock").read_text() == before


def test_dvc_yaml_runs_every_step_per_dataset() -> None:
    from prlp.config import load_params
    from prlp.paths import REPO_ROOT
    from prlp.pipeline.sources import SOURCES as KNOWN

    params = load_params(REPO_ROOT / "params.yaml")
    assert params.datasets and set(params.datasets) <= set(KNOWN)
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    assert set(stages) == {*PER_DATASET, "metrics"}
    assert all(stages[name]["foreach"] == "${datasets}" for name in PER_DATASET)


def test_bags_are_read_from_their_partitions_never_perceived_again(tmp_path: Path) -> None:
    """import@bags reads the ingest's per-bag partitions (the raw bags are gone): no perception."""
    import pandas as pd
    from dvc_harness import VENV_BIN

    from prlp.bags.partitions import collect_tracks

    project = new_project(tmp_path / "repo", tmp_path / "no-shared", {**FAST, "datasets": ["bags"]})
    prlp = str(VENV_BIN / "prlp")
    landing = tmp_path / "landing"
    synth = ["synth", "-o", str(landing), "--scenario", "crossing", "--duration", "6"]
    project.run(prlp, *synth, "--image", "none", "--count", "2")
    bags = sorted(str(p) for p in landing.glob("*.mcap"))
    sensors = ["--sensors", str(landing / "sensors.yaml")]
    project.run(prlp, "ingest", *bags, "-o", "data/interim", *sensors, "--no-progress")
    shutil.rmtree(landing)  # nothing left to perceive: only the partitions remain
    project.dvc("add", "data/interim/tracks", "data/interim/manifest.parquet")  # as the flow does
    out = project.dvc("repro", "import@bags").stdout
    assert ran_stages(out) == {"sources@bags", "import@bags"}
    tracks = pd.read_parquet(project.root / "data" / "interim" / "bags" / "tracks.parquet")
    expected = collect_tracks(project.root / "data" / "interim")
    pd.testing.assert_frame_equal(tracks.reset_index(drop=True), expected.reset_index(drop=True))
    manifest = pd.read_parquet(project.root / "data" / "interim" / "manifest.parquet")
    listed = json.loads((project.root / "data" / "interim" / "bags" / "bags.json").read_text())
    assert listed["bag_ids"] == sorted(manifest.loc[manifest["status"] == "ingested", "bag_id"])
    assert len(listed["bag_ids"]) == 2
    deps = [d["path"] for d in project.lock()["import@bags"]["deps"]]
    assert "data/external/bags" in deps and "prlp/bags/partitions.py" in deps
    assert not any(d.startswith(("prlp/perception", "data/raw")) for d in deps)
    assert ran_stages(project.dvc("repro", "import@bags").stdout) == {"sources@bags"}
    # a new manifest (here: one bag dropped from it) reruns the import, through the marker
    marker_before = (project.root / "data" / "external" / "bags.json").read_text()
    dropped = manifest[manifest["bag_id"] != listed["bag_ids"][0]]
    dropped.to_parquet(project.root / "data" / "interim" / "manifest.parquet", index=False)
    out = project.dvc("repro", "import@bags").stdout
    assert ran_stages(out) == {"sources@bags", "import@bags"}
    assert (project.root / "data" / "external" / "bags.json").read_text() != marker_before
    after = json.loads((project.root / "data" / "interim" / "bags" / "bags.json").read_text())
    assert after["bag_ids"] == listed["bag_ids"][1:]
