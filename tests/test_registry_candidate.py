"""The files a candidate is gated on must be the ones its run's lineage describes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from prlp.errors import InputError
from prlp.registry.candidate import CandidateFiles, CandidateMetrics, check_lineage


def _md5(path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


@pytest.fixture
def project(tmp_path):
    metrics = tmp_path / "proj" / "metrics"
    metrics.mkdir(parents=True)
    (metrics / "risk.json").write_text(json.dumps({"kitti": {"accuracy": 0.9}}))
    (metrics / "clustering.json").write_text(json.dumps({"kitti": {"k": 4}}))
    tags = {  # as log_retrain records the dvc.lock it read (prlp.dvc.<stage>.out.<path>)
        "prlp.dvc.metrics.out.metrics/risk.json": _md5(metrics / "risk.json"),
        "prlp.dvc.metrics.out.metrics/clustering.json": _md5(metrics / "clustering.json"),
        "prlp.dvc.evaluate_kitti.dep.data/processed/kitti/features.parquet": "abc",
    }
    return metrics, tags


def test_metrics_the_lock_recorded_pass(project):
    metrics, tags = project
    check_lineage(CandidateFiles.locate(metrics), tags)
    check_lineage(CandidateFiles.locate(metrics / "risk.json"), tags)


@pytest.mark.parametrize("name", ["risk.json", "clustering.json"])
def test_metrics_changed_since_the_recorded_repro_are_refused(project, name):
    # A stale dvc.lock (or another workspace's metrics): the run's audit and recipe ids, which
    # decide the champion comparison, would describe other numbers.
    metrics, tags = project
    (metrics / name).write_text(json.dumps({"kitti": {"accuracy": 0.99, "k": 4}}))
    with pytest.raises(InputError, match=rf"{name}.*not the file the run's dvc.lock recorded"):
        check_lineage(CandidateFiles.locate(metrics), tags)


def test_metrics_outside_the_project_must_be_a_copy_of_what_the_lock_recorded(project, tmp_path):
    """Hand-made numbers in another folder would be gated under the run's audit and recipe ids."""
    metrics, tags = project
    elsewhere = tmp_path / "hand-made"
    elsewhere.mkdir()
    (elsewhere / "risk.json").write_text(json.dumps({"kitti": {"accuracy": 0.99}}))
    with pytest.raises(InputError, match=r"recorded for an output named risk\.json"):
        check_lineage(CandidateFiles.locate(elsewhere), tags)
    (elsewhere / "risk.json").write_bytes((metrics / "risk.json").read_bytes())  # a true copy
    check_lineage(CandidateFiles.locate(elsewhere), tags)
    check_lineage(CandidateFiles.locate(metrics), {})  # a run without a lock: nothing to check
    with pytest.raises(InputError, match="given in memory"):
        check_lineage(None, tags)  # in-memory numbers cannot be checked against the lock


def _predictor(root):
    folder = root / "models" / "kitti" / "predictor"
    (folder / "classifier").mkdir(parents=True)
    (folder / "predictor.json").write_text('{"t_pred": 5}')
    (folder / "classifier" / "phi_all.json").write_text('{"kernel": "rbf"}')
    return folder


def test_dvc_dir_md5_is_the_hash_dvc_records(tmp_path):
    """The predictor check hashes a folder as DVC 3 does: compared with a real `dvc add`."""
    import subprocess
    import sys

    import yaml

    from prlp.registry.candidate import dvc_dir_md5

    root = tmp_path / "repo"
    folder = _predictor(root)
    (folder / "a b.bin").write_bytes(bytes(range(256)))  # a space, binary content
    dvc = [str(Path(sys.executable).parent / "dvc")]
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run([*dvc, "init", "-q"], cwd=root, check=True)
    subprocess.run([*dvc, "add", "-q", "models/kitti/predictor"], cwd=root, check=True)
    recorded = yaml.safe_load((root / "models" / "kitti" / "predictor.dvc").read_text())
    assert dvc_dir_md5(folder) == recorded["outs"][0]["md5"]


def test_a_predictor_swapped_since_the_recorded_repro_is_refused(project):
    """The metrics are the lock's, the model beside them is not: the gate would judge another."""
    from prlp.registry.candidate import dvc_dir_md5

    metrics, tags = project
    folder = _predictor(metrics.parent)
    tags = {**tags, "prlp.dvc.assemble@kitti.out.models/kitti/predictor": dvc_dir_md5(folder)}
    check_lineage(CandidateFiles.locate(metrics), tags, folder)
    (folder / "classifier" / "phi_all.json").write_text('{"kernel": "linear"}')
    with pytest.raises(InputError, match=r"predictor: not the folder the run's dvc.lock recorded"):
        check_lineage(CandidateFiles.locate(metrics), tags, folder)
    elsewhere = metrics.parent / "elsewhere" / "predictor"  # a swapped copy in another folder
    elsewhere.parent.mkdir()
    folder.rename(elsewhere)
    with pytest.raises(InputError, match="measured another model"):
        check_lineage(CandidateFiles.locate(metrics), tags, elsewhere)
    check_lineage(None, {}, elsewhere)  # a run without a lock: nothing to compare


def test_candidate_metrics_are_read_once_from_a_folder_or_its_risk_file(project):
    metrics, _ = project
    for where in (metrics, metrics / "risk.json"):
        candidate = CandidateMetrics.load(where)
        assert candidate.files == CandidateFiles.locate(metrics)
        assert candidate.risk["kitti"].accuracy == 0.9
        assert candidate.clustering == {"kitti": {"k": 4}}
    given = CandidateMetrics.load({"kitti": {"accuracy": 0.5}})
    assert given.files is None and given.clustering is None


@pytest.mark.parametrize("content", ["[1, 2]", "not json"])
def test_unreadable_candidate_metrics_name_the_file(project, content):
    metrics, _ = project
    (metrics / "risk.json").write_text(content)
    with pytest.raises(InputError, match=r"risk\.json"):
        CandidateMetrics.load(metrics)


def test_outputs_linked_from_a_cache_are_still_checked(project, tmp_path):
    """With DVC's ``cache.type: symlink`` an output resolves into the cache, not its own path.

    The check knows a file by its path as given too, so a linked risk.json that changed since
    the recorded repro is still refused (the resolved path alone matched no lock entry).
    """
    metrics, tags = project
    cache = tmp_path / "cache" / "files" / "md5" / "ab"
    cache.mkdir(parents=True)
    stored = cache / "cdef0123"
    stored.write_text(json.dumps({"kitti": {"accuracy": 0.99}}))  # not what the lock recorded
    (metrics / "risk.json").unlink()
    (metrics / "risk.json").symlink_to(stored)
    with pytest.raises(InputError, match=r"risk\.json.*not the file the run's dvc.lock recorded"):
        check_lineage(CandidateFiles.locate(metrics), tags)
    tags = {**tags, "prlp.dvc.metrics.out.metrics/risk.json": _md5(stored)}
    check_lineage(CandidateFiles.locate(metrics), tags)  # the same bytes pass


def test_a_path_is_matched_as_its_tag_key_writes_it(tmp_path):
    """MLflow tag keys replace characters such as '@' or '+': a path holding one still matches."""
    metrics = tmp_path / "proj" / "data" / "metrics" / "kitti+dut"
    metrics.mkdir(parents=True)
    (metrics / "risk.json").write_text("{}")
    tags = {"prlp.dvc.metrics.out.data/metrics/kitti_dut/risk.json": "0" * 32}
    with pytest.raises(InputError, match=r"not the file the run's dvc\.lock recorded"):
        check_lineage(CandidateFiles.locate(metrics), tags)
