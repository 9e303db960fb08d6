"""The Prefect flows on synthetic bags, under the session's one Prefect test harness.

Bags are written once per session with :func:`prlp.sim.drive.write_drive` (LiDAR only, short
drives) plus one truncated copy that must be quarantined.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

GOOD = (("crossing", 1), ("yielding", 2), ("mixed", 3))


@pytest.fixture(scope="module")
def harness(prefect_harness):
    """The session's Prefect test harness (``tests/conftest.py``), shared with the fault tests."""
    return prefect_harness


@pytest.fixture(scope="session")
def bag_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three good synthetic bags (ROS 1, LiDAR only, 1.5 s) and one truncated bag."""
    from prlp.sim.drive import DriveOptions, write_drive
    from prlp.sim.lidar import LidarModel

    out = tmp_path_factory.mktemp("bags")
    opts = DriveOptions(
        camera_hz=0, image="none", detections=False, lidar=LidarModel(azimuth_steps=900)
    )
    for scenario, seed in GOOD:
        write_drive(
            out / f"{scenario}.bag", scenario, "ros1", seed=seed, duration_s=1.5, options=opts
        )
    for truth in out.glob("*.truth.parquet"):
        truth.unlink()
    good = (out / "crossing.bag").read_bytes()
    (out / "broken.bag").write_bytes(good[: len(good) // 3])
    return out


def make_project(root: Path, bags: Path, *, names: tuple[str, ...] | None = None) -> Path:
    landing = root / "data" / "landing"
    landing.mkdir(parents=True)
    for bag in sorted(bags.iterdir()):
        if names is None or bag.name in names:
            shutil.copy2(bag, landing / bag.name)
    return root


def tracks_of(root: Path) -> pd.DataFrame:
    from prlp.bags.partitions import collect_tracks

    df = collect_tracks(root / "data" / "interim")
    return df.sort_values(["bag_id", "track_id", "frame"]).reset_index(drop=True)


def git_dvc_repo(root: Path) -> None:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "DVC_SITE_CACHE_DIR": str(root / ".dvc-site")}

    def run(*args: str) -> None:
        subprocess.run(args, cwd=root, env=env, check=True, capture_output=True)

    run("git", "init", "-q")
    run("git", "config", "user.email", "t@example.org")
    run("git", "config", "user.name", "t")
    run(sys.executable, "-m", "dvc", "init", "-q")
    run(sys.executable, "-m", "dvc", "remote", "add", "-d", "local", str(root / ".remote"))
    (root / "params.yaml").write_text("orchestration:\n  git_commit: true\n  retry_delay_s: 0.1\n")
    run("git", "add", ".")
    run("git", "commit", "-q", "-m", "init")


@pytest.fixture(scope="module")
def reference(harness, bag_dir, tmp_path_factory):
    """One threads-runner ingest of every bag into a git + DVC project with a local remote."""
    from flows.ingest import ingest

    root = make_project(tmp_path_factory.mktemp("reference") / "proj", bag_dir)
    git_dvc_repo(root)
    return root, ingest(str(root), return_state=True)


def test_ingest_quarantines_corrupt_bag_versions_data_and_rerun_is_noop(reference):
    from flows.ingest import ingest

    root, state = reference
    summary = state.result()
    assert state.is_completed() and state.name == "Quarantined"
    assert sorted(summary.ingested) == ["crossing.bag", "mixed.bag", "yielding.bag"]
    assert list(summary.quarantined) == ["broken.bag"]
    data = root / "data"
    assert sorted(p.name for p in (data / "raw").iterdir()) == sorted(summary.ingested)
    assert not list((data / "landing").iterdir())
    assert (data / "quarantine" / "broken.bag").exists()
    error = (data / "quarantine" / "broken.bag.error.json").read_text()
    assert "broken.bag" in error and summary.quarantined["broken.bag"] in error
    manifest = pd.read_parquet(data / "interim" / "manifest.parquet")
    assert manifest.set_index("name")["status"].to_dict() == {
        "broken.bag": "quarantined",
        "crossing.bag": "ingested",
        "mixed.bag": "ingested",
        "yielding.bag": "ingested",
    }
    tracks = tracks_of(root)
    assert set(tracks["bag_id"]) == set(manifest.loc[manifest.status == "ingested", "bag_id"])
    assert len(tracks) == summary.tracks > 0
    # Data version: raw bags added to DVC, pushed to the local remote, .dvc file committed.
    assert (data / "raw.dvc").exists() and summary.version["pushed"]
    assert summary.version["commit"]
    log = subprocess.run(["git", "log", "--oneline"], cwd=root, capture_output=True, text=True)
    assert "data: ingest" in log.stdout
    assert any((root / ".remote").rglob("*"))

    again = ingest(str(root), return_state=True)
    assert again.name == "Completed"
    assert again.result().ingested == [] and again.result().quarantined == {}
    pd.testing.assert_frame_equal(tracks_of(root), tracks)


def test_interrupted_ingest_resumes_to_the_same_result(reference, bag_dir, tmp_path, monkeypatch):
    from flows import bagstore
    from flows.ingest import ingest

    clean = reference[0]
    crashed = make_project(tmp_path / "crashed", bag_dir)
    real_move = bagstore.move
    calls = []

    def crash_after_first(source: Path, target: Path) -> None:
        calls.append(source)
        if len(calls) > 1:
            raise RuntimeError("killed")
        real_move(source, target)

    monkeypatch.setattr(bagstore, "move", crash_after_first)
    state = ingest(str(crashed), return_state=True)
    assert state.is_failed()
    left = sorted(p.name for p in (crashed / "data" / "landing").iterdir())
    assert len(left) == 3  # one bag moved, then killed
    monkeypatch.setattr(bagstore, "move", real_move)
    summary = ingest(str(crashed))
    assert summary.ingested == [] and sorted(summary.skipped) == left
    pd.testing.assert_frame_equal(tracks_of(crashed), tracks_of(clean))
    for folder in ("raw", "quarantine", "landing"):
        assert sorted(p.name for p in (crashed / "data" / folder).iterdir()) == sorted(
            p.name for p in (clean / "data" / folder).iterdir()
        )


def test_ingest_on_a_dask_cluster_of_two_processes_gives_the_thread_tracks(
    reference, bag_dir, tmp_path, monkeypatch
):
    """Issues 8 + 10: a Dask LocalCluster (2 worker processes), chosen by env with no code
    change, ingests the same tracks as the thread runner."""
    from distributed import Client, LocalCluster
    from prefect.settings import PREFECT_API_URL

    from flows.ingest import ingest

    names = ("mixed.bag", "yielding.bag")
    # an existing cluster's workers report to the Prefect API they are configured with
    monkeypatch.setenv("PREFECT_API_URL", PREFECT_API_URL.value())
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        monkeypatch.setenv("PRLP_TASK_RUNNER", "dask")
        monkeypatch.setenv("PRLP_DASK_ADDRESS", cluster.scheduler_address)
        remote = make_project(tmp_path / "remote", bag_dir, names=names)
        summary = ingest(str(remote))
        with Client(cluster) as client:
            workers = client.scheduler_info()["workers"]
            assert len(workers) == 2
            pids = client.run(os.getpid)
    assert os.getpid() not in pids.values()
    assert summary.runner == f"dask ({cluster.scheduler_address})"
    assert sorted(summary.ingested) == sorted(names)
    expected = tracks_of(reference[0])
    stems = expected["scene"].str.rsplit("-", n=1).str[0]
    expected = expected[stems.isin(["mixed", "yielding"])].reset_index(drop=True)
    pd.testing.assert_frame_equal(tracks_of(remote), expected)


def test_retrain_lock_times_out_while_another_retrain_holds_it(tmp_path):
    from filelock import FileLock

    from flows.runners import retrain_lock
    from prlp.config import OrchestrationParams

    lock = tmp_path / ".prlp" / "retrain.lock"
    lock.parent.mkdir()
    with (
        FileLock(lock),
        pytest.raises(TimeoutError, match="another retrain"),
        retrain_lock(tmp_path, OrchestrationParams(lock_timeout_s=0.2)),
    ):
        pass


def test_runner_choice_from_env_and_errors(monkeypatch):
    from flows.runners import describe, resolve
    from prlp.config import OrchestrationParams
    from prlp.errors import ConfigError

    params = OrchestrationParams()
    assert describe(resolve(params)) == "threads (2)"
    monkeypatch.setenv("PRLP_TASK_RUNNER", "dask")
    monkeypatch.setenv("PRLP_DASK_ADDRESS", "tcp://10.0.0.1:8786")
    assert describe(resolve(params)) == "dask (tcp://10.0.0.1:8786)"
    monkeypatch.setenv("PRLP_TASK_RUNNER", "spark")
    with pytest.raises(ConfigError, match="PRLP_TASK_RUNNER"):
        resolve(params)


def test_transient_errors_are_retried_but_bad_bags_are_not():
    from prefect.states import Failed

    from flows.ingest import _transient
    from prlp.errors import BagError

    assert _transient(None, None, Failed(data=OSError("NFS hiccup")))
    assert not _transient(None, None, Failed(data=BagError("x.bag: truncated")))
    assert not _transient(None, None, Failed(data=KeyError("a bug")))  # a bug is not retried


def test_retrain_reproduces_registers_and_gates_a_model(
    harness, shared_data, tmp_path, monkeypatch
):
    """`dvc repro` of the real pipeline on a small KITTI slice, MLflow run, registry, gate."""
    from dvc_harness import FAST, make_shared_slice, new_project
    from mlflow import MlflowClient
    from prefect.artifacts import Artifact

    from flows.retrain import retrain

    shared = make_shared_slice(shared_data, tmp_path / "shared")
    project = new_project(tmp_path / "proj", shared, {**FAST, "datasets": ["kitti"]})
    for key in ("PRLP_SHARED_DATA", "PRLP_HOME", "DVC_SITE_CACHE_DIR", "GIT_AUTHOR_NAME"):
        monkeypatch.setenv(key, project.env[key])
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    result = retrain(str(project.root))
    assert result.version == "1" and result.reason
    assert set(result.metrics) == {"kitti"} and 0 <= result.metrics["kitti"]["accuracy"] <= 1
    uri = f"sqlite:///{project.root / '.prlp' / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri, registry_uri=uri)
    alias = "champion" if result.promoted else "challenger"
    assert str(client.get_model_version_by_alias("prlp-risk", alias).version) == "1"
    run_tags = client.get_run(result.run_id).data.tags
    assert run_tags["prlp.registered"] == "kitti"
    # the gated metrics were bound to the lock the run's lineage came from (check_lineage)
    assert len(run_tags["prlp.dvc.metrics.out.metrics/risk.json"]) == 32
    artifact = Artifact.get("prlp-retrain")
    assert artifact is not None and "prlp-risk v1" in str(artifact.data)
    assert (project.root / "dvc.lock").exists()
    # the run report is built and logged to the run on every retrain
    assert result.report == str(project.root / "reports" / "report.html")
    logged = [a.path for a in client.list_artifacts(result.run_id, "report")]
    assert logged == ["report/report.html"]

    # a report that fails after the gate acted fails the run, saying what the gate did
    import shutil

    from prlp.errors import PRLPError

    shutil.rmtree(project.root / "reports")
    (project.root / "reports").write_text("a file where the report folder goes")
    with pytest.raises(PRLPError, match=r"prlp-risk v2 was (promoted to champion|rejected) \("):
        retrain(str(project.root))
    assert client.get_model_version("prlp-risk", "2") is not None  # the gate's decision stays
    artifact = Artifact.get("prlp-retrain")
    assert artifact is not None and "Run report failed" in str(artifact.data)
    assert "reports" in str(artifact.data)


def test_cli_ingests_a_bag_given_by_path_by_copying_it(harness, bag_dir, tmp_path):
    from typer.testing import CliRunner

    from prlp.cli import app

    project = tmp_path / "proj"
    project.mkdir()
    bag = bag_dir / "yielding.bag"
    result = CliRunner().invoke(
        app, ["flow", "ingest", str(bag), "--project", str(project), "--runner", "sequential"]
    )
    assert result.exit_code == 0, result.output
    assert "ingest: 1 ingested, 0 quarantined" in result.output
    assert bag.exists() and (project / "data" / "raw" / "yielding.bag").exists()
    assert "not a DVC repository" in result.output


def test_ray_runner_without_prefect_ray_is_a_clear_config_error(monkeypatch):
    import importlib.util

    from flows.runners import resolve, task_runner
    from prlp.config import OrchestrationParams
    from prlp.errors import ConfigError

    if importlib.util.find_spec("prefect_ray") is not None:
        pytest.skip("prefect-ray is installed")
    with pytest.raises(ConfigError, match="pip install prefect-ray"):
        task_runner(resolve(OrchestrationParams(task_runner="ray")))


# ------------------------------------------------------------------ issue 15 / 17 ingest probes
def _quiet_project(root: Path, bags: Path, names: tuple[str, ...]) -> Path:
    make_project(root, bags, names=names)
    _quiet_project_params(root)
    return root


def _quiet_project_params(root: Path) -> None:
    (root / "params.yaml").write_text(
        "orchestration:\n  dvc_add: false\n  task_runner: sequential\n  retry_delay_s: 0.1\n"
    )


def test_a_code_bug_fails_the_run_and_leaves_the_bag_for_the_next_night(
    harness, bag_dir, tmp_path, monkeypatch
):
    """#15.2: only bad input is quarantined; a bug fails the run loudly, the bag stays in landing
    and is ingested by the next (fixed) run."""
    import prlp.perception.pipeline as pipeline
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag",))
    real = pipeline.perceive

    def buggy(*args, **kwargs):
        raise KeyError("a bug in perception")

    monkeypatch.setattr(pipeline, "perceive", buggy)
    state = ingest(str(root), return_state=True)
    assert state.is_failed()
    assert isinstance(state.result(raise_on_failure=False), KeyError)  # the type, not a string
    data = root / "data"
    assert (data / "landing" / "crossing.bag").exists()
    assert not (data / "quarantine").exists() or not any((data / "quarantine").iterdir())
    monkeypatch.setattr(pipeline, "perceive", real)
    summary = ingest(str(root))
    assert summary.ingested == ["crossing.bag"] and not summary.quarantined
    assert (data / "raw" / "crossing.bag").exists()


def test_manifest_paths_never_become_write_targets_outside_their_folder(harness, bag_dir, tmp_path):
    """#17.4: a manifest row whose path is ../../outside/evil.bag does not move the bag there."""
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag", "yielding.bag"))
    ingest(str(root))
    data = root / "data"
    manifest_file = data / "interim" / "manifest.parquet"
    manifest = pd.read_parquet(manifest_file)
    manifest["path"] = "../../outside/evil.bag"
    manifest.to_parquet(manifest_file, index=False)
    # the bags come back to the landing zone (an interrupted move): the rerun only moves them
    for name in ("crossing.bag", "yielding.bag"):
        shutil.copy2(bag_dir / name, data / "landing" / name)
    summary = ingest(str(root))
    assert sorted(summary.skipped) == ["crossing.bag", "yielding.bag"]
    assert not (tmp_path / "outside").exists() and not (root.parent / "outside").exists()
    assert sorted(p.name for p in (data / "raw").iterdir()) == ["crossing.bag", "yielding.bag"]
    assert not list((data / "landing").iterdir())


def test_same_stem_in_two_formats_and_on_two_nights_gives_unique_tracks(harness, bag_dir, tmp_path):
    """#17 duplicate rows: x.bag + x.mcap, then another x.bag the next night: every scene and
    (track_id, frame) unique, merged table valid, the first night's bags kept."""
    from flows.ingest import ingest
    from prlp.bags.partitions import collect_tracks
    from prlp.sim.drive import DriveOptions, write_drive
    from prlp.sim.lidar import LidarModel

    root = tmp_path / "proj"
    landing = root / "data" / "landing"
    landing.mkdir(parents=True)
    (root / "params.yaml").write_text(
        "orchestration:\n  dvc_add: false\n  task_runner: sequential\n"
    )
    opts = DriveOptions(
        camera_hz=0, image="none", detections=False, lidar=LidarModel(azimuth_steps=900)
    )
    shutil.copy2(bag_dir / "crossing.bag", landing / "x.bag")
    write_drive(landing / "x.mcap", "crossing", "mcap", seed=1, duration_s=1.5, options=opts)
    first = ingest(str(root))
    assert sorted(first.ingested) == ["x.bag", "x.mcap"]
    shutil.copy2(bag_dir / "yielding.bag", landing / "x.bag")  # another drive, the same name
    second = ingest(str(root))
    assert second.ingested == ["x.bag"]
    tracks = collect_tracks(root / "data" / "interim")  # validates: no duplicate keys
    manifest = pd.read_parquet(root / "data" / "interim" / "manifest.parquet")
    assert len(manifest) == 3 and manifest["scene"].is_unique
    assert set(tracks["bag_id"]) == set(manifest["bag_id"])
    assert not tracks.duplicated(["track_id", "frame"]).any()
    raw = {p.name for p in (root / "data" / "raw").iterdir() if not p.name.endswith(".parquet")}
    assert len(raw) == 3 and {"x.bag", "x.mcap"} <= raw  # the 2nd x.bag: <id8>-x.bag


def test_a_new_bag_is_the_only_one_perceived_and_a_params_change_rereads(
    harness, bag_dir, tmp_path, monkeypatch
):
    """#15.1: nothing re-perceives a bag whose id and ingest params are unchanged."""
    import prlp.bags.ingest as ingest_module
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag", "yielding.bag"))
    ingest(str(root))
    manifest_file = root / "data" / "interim" / "manifest.parquet"
    before = pd.read_parquet(manifest_file)
    real, read = ingest_module.ingest_bag, []

    def counting(path, *args, **kwargs):
        read.append(Path(path).name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(ingest_module, "ingest_bag", counting)
    shutil.copy2(bag_dir / "mixed.bag", root / "data" / "landing" / "mixed.bag")
    summary = ingest(str(root))
    assert read == ["mixed.bag"] and summary.ingested == ["mixed.bag"]
    after = pd.read_parquet(manifest_file).set_index("bag_id")
    pd.testing.assert_frame_equal(after.loc[before["bag_id"]].reset_index(), before)
    # a changed ingest parameter: the stored bags are read again (from data/raw), once
    read.clear()
    summary = ingest(str(root), overrides={"ingest.max_range_m": 20.0})
    assert sorted(read) == ["crossing.bag", "mixed.bag", "yielding.bag"]
    assert sorted(summary.reread) == sorted(read) and summary.ingested == []
    keys = pd.read_parquet(manifest_file)["ingest_key"]
    assert keys.nunique() == 1 and keys.iloc[0] not in set(before["ingest_key"])
    read.clear()
    ingest(str(root), overrides={"ingest.max_range_m": 20.0})
    assert read == []


def test_a_stored_bag_that_fails_its_re_read_is_quarantined_with_its_error(
    harness, bag_dir, tmp_path
):
    """A stored bag damaged on disk, read again for a params change: moved from raw/ to
    quarantine/ with an error file, its manifest row says so, the others stay trained on."""
    from flows.ingest import ingest
    from prlp.bags.partitions import collect_tracks

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag", "yielding.bag"))
    ingest(str(root))
    raw, quarantine = root / "data" / "raw", root / "data" / "quarantine"
    damaged = (raw / "crossing.bag").read_bytes()
    (raw / "crossing.bag").write_bytes(damaged[: len(damaged) // 3])
    summary = ingest(str(root), overrides={"ingest.max_range_m": 20.0})
    assert list(summary.quarantined) == ["crossing.bag"] and summary.reread == ["yielding.bag"]
    assert not (raw / "crossing.bag").exists() and (quarantine / "crossing.bag").is_file()
    assert (quarantine / "crossing.bag.error.json").is_file()
    manifest = pd.read_parquet(root / "data" / "interim" / "manifest.parquet").set_index("name")
    assert manifest.loc["crossing.bag", "status"] == "quarantined"
    assert (root / manifest.loc["crossing.bag", "path"]).is_file()
    tracks = collect_tracks(root / "data" / "interim")
    assert set(tracks["bag_id"]) == {manifest.loc["yielding.bag", "bag_id"]}


def test_an_interrupted_quarantine_of_a_stored_bag_is_finished_by_the_next_run(
    harness, bag_dir, tmp_path, monkeypatch
):
    """The run dies after committing the failed re-read, before the bag leaves raw/: the next
    run (nothing to read) moves it, so raw/ never versions the damaged bag as good."""
    import flows.bagstore as bagstore
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag",))
    ingest(str(root))
    raw, quarantine = root / "data" / "raw", root / "data" / "quarantine"
    damaged = (raw / "crossing.bag").read_bytes()
    (raw / "crossing.bag").write_bytes(damaged[: len(damaged) // 3])
    real_move = bagstore.move

    def dies(source, target):
        raise OSError("power cut")

    monkeypatch.setattr(bagstore, "move", dies)
    with pytest.raises(OSError, match="power cut"):
        ingest(str(root), overrides={"ingest.max_range_m": 20.0})
    assert (raw / "crossing.bag").is_file() and not (quarantine / "crossing.bag").exists()
    monkeypatch.setattr(bagstore, "move", real_move)
    summary = ingest(str(root), overrides={"ingest.max_range_m": 20.0})
    assert summary.skipped == [] and summary.quarantined == {}
    assert not (raw / "crossing.bag").exists() and (quarantine / "crossing.bag").is_file()


def test_a_relative_detector_path_is_read_from_the_project_not_the_cwd(
    harness, bag_dir, tmp_path, monkeypatch
):
    """``ingest.onnx_model: models/det.onnx`` with the flow started elsewhere (``-C``): the key
    counts that file; without it the run stops before any bag moves."""
    from flows.ingest import ingest
    from prlp.bags.partitions import ingest_key
    from prlp.config import IngestParams
    from prlp.errors import ConfigError

    root = make_project(tmp_path / "proj", bag_dir, names=("crossing.bag",))
    (root / "params.yaml").write_text(
        "ingest:\n  onnx_model: models/det.onnx\n"
        "orchestration:\n  dvc_add: false\n  task_runner: sequential\n"
    )
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="no such ONNX detector file"):
        ingest(str(root))
    assert (root / "data" / "landing" / "crossing.bag").is_file()
    (root / "models").mkdir()
    (root / "models" / "det.onnx").write_bytes(b"a detector (LiDAR-only bags never run it)")
    assert ingest(str(root)).ingested == ["crossing.bag"]
    key = pd.read_parquet(root / "data" / "interim" / "manifest.parquet")["ingest_key"].iloc[0]
    assert key == ingest_key(IngestParams(onnx_model=str(root / "models" / "det.onnx")))


def test_flow_ingest_of_a_missing_project_fails(harness, tmp_path):
    """#17.3: `prlp flow ingest -C /nonexistent` exits non-zero, and creates nothing."""
    from typer.testing import CliRunner

    from prlp.cli import app

    missing = tmp_path / "nonexistent"
    result = CliRunner().invoke(app, ["flow", "ingest", "-C", str(missing)])
    assert result.exit_code != 0
    assert "no such project directory" in f"{result.output} {result.exception}"
    assert not missing.exists()


def test_flow_ingest_exit_code_tells_quarantined_bags(harness, bag_dir, tmp_path):
    """#17.3: `prlp flow ingest` exits EXIT_PARTIAL (4) when some bag was quarantined."""
    from typer.testing import CliRunner

    from prlp.cli import app

    root = _quiet_project(tmp_path / "proj", bag_dir, ("broken.bag", "crossing.bag"))
    result = CliRunner().invoke(app, ["flow", "ingest", "-C", str(root)])
    assert result.exit_code == 4, result.output
    assert "1 ingested, 1 quarantined" in result.output


def test_bags_given_by_path_are_copied_to_where_the_manifest_says(harness, bag_dir, tmp_path):
    """A good and a corrupt bag outside the landing zone: both are copied (never moved) to the
    path their manifest row names, raw/ or quarantine/, and the originals stay."""
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ())
    given = [bag_dir / "crossing.bag", bag_dir / "broken.bag"]
    summary = ingest(str(root), paths=[str(p) for p in given])
    assert summary.ingested == ["crossing.bag"] and list(summary.quarantined) == ["broken.bag"]
    manifest = pd.read_parquet(root / "data" / "interim" / "manifest.parquet")
    for row in manifest.itertuples():
        assert (root / row.path).is_file(), row.path
    assert all(p.is_file() for p in given)


def test_two_bags_given_by_path_with_one_name_are_both_ingested(harness, bag_dir, tmp_path):
    """Two drives both named x.bag (other folders): both rows, two raw copies, both tracked."""
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ())
    given = []
    for folder, drive in (("a", "crossing.bag"), ("b", "yielding.bag")):
        (tmp_path / folder).mkdir()
        given.append(shutil.copy2(bag_dir / drive, tmp_path / folder / "x.bag"))
    summary = ingest(str(root), paths=[str(p) for p in given])
    assert summary.ingested == ["x.bag", "x.bag"]
    manifest = pd.read_parquet(root / "data" / "interim" / "manifest.parquet")
    assert len(manifest) == 2 and manifest["path"].is_unique
    for row in manifest.itertuples():
        assert (root / row.path).read_bytes() in {p.read_bytes() for p in given}, row.path
    assert set(tracks_of(root)["bag_id"]) == set(manifest["bag_id"])


def test_two_corrupt_bags_with_one_name_are_both_reported(harness, bag_dir, tmp_path):
    """Two bad drives both named x.bag: the summary names each by its path, none is lost."""
    from flows.ingest import ingest

    root = _quiet_project(tmp_path / "proj", bag_dir, ())
    given = []
    for folder, cut in (("a", 4000), ("b", 6000)):
        (tmp_path / folder).mkdir()
        given.append(tmp_path / folder / "x.bag")
        given[-1].write_bytes((bag_dir / "crossing.bag").read_bytes()[:cut])
    summary = ingest(str(root), paths=[str(p) for p in given])
    assert summary.ingested == [] and sorted(summary.quarantined) == sorted(map(str, given))
    assert summary.message.startswith("0 ingested, 2 quarantined")
    assert len(list((root / "data" / "quarantine").glob("*x.bag"))) == 2


def test_a_landing_sensors_file_unlike_the_stored_one_is_refused_and_kept(
    harness, bag_dir, tmp_path
):
    """A new rig's sensors.yaml in the landing zone: the run stops before reading a bag, and
    neither sensors file nor the landed bag is moved or deleted."""
    from flows.ingest import ingest
    from prlp.bags.sensors import dump_sensors
    from prlp.errors import InputError
    from prlp.sim.drive import DriveOptions, synthetic_sensors

    root = _quiet_project(tmp_path / "proj", bag_dir, ("crossing.bag",))
    landing, raw = root / "data" / "landing", root / "data" / "raw"
    raw.mkdir(parents=True)
    dump_sensors(synthetic_sensors(DriveOptions(camera_hz=0)), raw / "sensors.yaml")
    stored = (raw / "sensors.yaml").read_bytes()
    (landing / "sensors.yaml").write_bytes(stored + b"# another rig\n")
    with pytest.raises(InputError, match="sensors file of the stored bags") as info:
        ingest(str(root))
    assert str(landing / "sensors.yaml") in str(info.value)
    assert (raw / "sensors.yaml").read_bytes() == stored
    assert (landing / "sensors.yaml").is_file() and (landing / "crossing.bag").is_file()
    assert not (root / "data" / "interim" / "manifest.parquet").exists()
    # the same file again is no conflict: the bag is read with it, the landing copy retired
    (landing / "sensors.yaml").write_bytes(stored)
    summary = ingest(str(root))
    assert summary.ingested == ["crossing.bag"], summary.quarantined
    assert (raw / "sensors.yaml").read_bytes() == stored
    assert not (landing / "sensors.yaml").exists()


def test_flow_nightly_exit_code_tells_quarantined_bags(harness, bag_dir, tmp_path):
    """`prlp flow nightly` exits EXIT_PARTIAL (4) when a bag was quarantined, as `flow ingest`.

    Only a broken bag lands and the DVC pipeline is empty, so the retrain is skipped; the
    exit code must still say that the night's input was not all taken.
    """
    from typer.testing import CliRunner

    from prlp.cli import app

    root = make_project(tmp_path / "proj", bag_dir, names=("broken.bag",))
    git_dvc_repo(root)
    _quiet_project_params(root)
    result = CliRunner().invoke(app, ["flow", "nightly", "-C", str(root)])
    assert result.exit_code == 4, result.output
    assert "0 ingested, 1 quarantined" in result.output
    assert "retrain: skipped (no new bags and the pipeline is up to date)" in result.output
    assert "quarantined broken.bag" in result.output


def test_the_bags_source_marker_is_the_same_in_two_clones_with_a_quarantined_bag(
    harness, bag_dir, tmp_path
):
    """dvc.lock must not depend on where the project lives: the ``sources@bags`` marker digests
    what the import reads from the manifest, not its error messages (which name the bag's
    absolute landing path) or its bag paths."""
    from typer.testing import CliRunner

    from prlp.cli import app
    from prlp.config import load_params
    from prlp.pipeline.sources import link_source

    markers, manifests = [], []
    for where in ("a/proj", "somewhere/else/proj"):
        root = _quiet_project(tmp_path / where, bag_dir, ("broken.bag", "crossing.bag"))
        result = CliRunner().invoke(app, ["flow", "ingest", "-C", str(root)])
        assert result.exit_code == 4, result.output
        marker = root / "data" / "external" / "bags.json"
        params = load_params(root / "params.yaml", {"datasets": ["bags"]})
        link_source("bags", params, root / "params.yaml", root, marker)
        markers.append(marker.read_text())
        manifests.append(pd.read_parquet(root / "data" / "interim" / "manifest.parquet"))
    errors = [m.loc[m["status"] == "quarantined", "error"].item() for m in manifests]
    assert errors[0] != errors[1]  # the messages name each project's own landing path ...
    assert markers[0] == markers[1]  # ... and the marker (so dvc.lock) is the same
    assert json.loads(markers[0])["manifest"].startswith("sha256:")
