"""The operations layer's pieces on their own: the one runner, the one bag finder, the typed
metrics readers, the merge and summary stages."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from prlp.errors import InputError
from prlp.io import write_json
from prlp.metrics import headline, read_classifier, read_clustering, read_risk, read_trajectory
from prlp.paths import bag_format, find_bags
from prlp.pipeline.merge import merge_metrics, write_summary
from prlp.pipeline.runner import THREAD_VARS, CommandError, dvc_env, run_command, run_dvc

# ----------------------------------------------------------------------------- runner


def test_commands_run_with_the_blas_pins_and_the_site_cache(tmp_path, monkeypatch):
    for var in (*THREAD_VARS, "DVC_SITE_CACHE_DIR"):
        monkeypatch.delenv(var, raising=False)
    code = "import os, sys; print(' '.join(os.environ[v] for v in sys.argv[1:]))"
    names = [*THREAD_VARS, "DVC_SITE_CACHE_DIR", "DVC_NO_ANALYTICS"]
    out = run_command([sys.executable, "-c", code, *names], tmp_path).stdout.split()
    assert out[: len(THREAD_VARS)] == ["1"] * len(THREAD_VARS)
    assert out[-2] == str(tmp_path.resolve() / ".prlp" / "dvc-site-cache")
    assert out[-1] == "1"
    env = dvc_env(tmp_path, {"PATH": "/usr/bin", "OMP_NUM_THREADS": "4"})
    assert env["OMP_NUM_THREADS"] == "4"  # an explicit choice is kept
    assert env["PATH"].split(os.pathsep)[0] == str(Path(sys.executable).parent)


def test_a_failed_command_is_one_error_class_with_its_output(tmp_path):
    with pytest.raises(CommandError) as info:
        run_dvc(["repro", "no-such-stage"], tmp_path)  # not a DVC repository
    assert info.value.returncode not in (0, None)
    assert str(info.value).startswith("`") and "failed in" in str(info.value)
    assert info.value.output.strip()
    proc = run_command(["git", "status"], tmp_path, check=False)
    assert proc.returncode != 0  # check=False returns instead
    with pytest.raises(CommandError, match="could not start"):
        run_command(["/nonexistent/tool"], tmp_path)
    with pytest.raises(CommandError, match="timed out"):
        run_command([sys.executable, "-c", "import time; time.sleep(30)"], tmp_path, timeout=0.5)


# ----------------------------------------------------------------------------- bag finder


def test_the_bag_finder_knows_every_format(tmp_path):
    from prlp.bags.fixtures import make_bag

    land = tmp_path / "landing"
    land.mkdir()
    make_bag(land / "a.bag", "ros1", sweeps=2)
    make_bag(land / "b.mcap", "mcap", sweeps=2)
    make_bag(land / "c.sqlite3", "sqlite3", sweeps=2)
    (land / "sensors.yaml").write_text("{}\n")
    (land / "d.bag.part").write_bytes(b"uploading")
    (land / ".hidden.bag").write_bytes(b"x")
    (land / "a.bag.truth.parquet").write_bytes(b"x")
    (land / "notes").mkdir()
    found = find_bags(land)
    assert [p.name for p in found] == ["a.bag", "b.mcap", "c.sqlite3"]
    assert [bag_format(p) for p in found] == ["ros1", "mcap", "sqlite3"]
    assert find_bags(tmp_path / "missing") == []


# ----------------------------------------------------------------------------- metrics


def _part(root: Path, ds: str, step: str, entry: dict) -> Path:
    return write_json({ds: entry}, root / ds / f"{step}.json")


TRAJ = {
    "t_pred": 3,
    "t_pred_study": [1, 3, 5],
    "ade": {"lstm": [0.1, 0.2, 0.4], "cv": [0.2, 0.3, 0.6]},
    "fde": {"lstm": [0.1, 0.3, 0.7], "cv": [0.2, 0.5, 0.9]},
    "views": {"paper": {"t_pred": 3, "ade": {"lstm": [1, 2, 3]}, "fde": {"lstm": [1, 2, 3]}}},
}
CLUS = {"k": 4, "method": "sc", "silhouette": {"sc": 0.41, "kpca_kmc": 0.3},
        "levels": {}, "naming": {"ok": False, "missing": ["Alert"], "rule": "r"}}  # fmt: skip
CLF = {"all": {"linear": {"accuracy": 0.8}, "cubic": {"accuracy": 0.9}},
       "ttc": {"linear": {"accuracy": 0.7}}, "best": {"all": "cubic", "ttc": "linear"}}  # fmt: skip
RISK = {"accuracy": 0.75, "labels": ["Dangerous", "Alert"], "confusion": [[3, 1], [0, 4]],
        "error": {"Dangerous": 0.25, "Alert": 0.0},
        "views": {"paper": {"accuracy": 0.8}}}  # fmt: skip


def test_readers_give_typed_views_and_the_headline(tmp_path):
    for step, entry in (("trajectory", TRAJ), ("clustering", CLUS), ("classifier", CLF),
                        ("risk", RISK)):  # fmt: skip
        _part(tmp_path, "kitti", step, entry)
    traj = read_trajectory(tmp_path / "kitti" / "trajectory.json")["kitti"]
    assert traj.at("ade", "lstm") == 0.2 and traj.at("fde", "cv", 5) == 0.9
    assert traj.at("ade", "lstm", 2) is None  # not a studied horizon
    assert traj.views["paper"].ade["lstm"] == (1.0, 2.0, 3.0)
    clus = read_clustering(tmp_path / "kitti" / "clustering.json")["kitti"]
    assert clus.naming is not None and not clus.naming.ok and clus.naming.missing == ("Alert",)
    clf = read_classifier(tmp_path / "kitti" / "classifier.json")["kitti"]
    assert clf.accuracy("all") == 0.9 and clf.accuracy("ttc", "cubic") is None
    risk = read_risk(tmp_path / "kitti" / "risk.json")["kitti"]
    assert (risk.dangerous_error, risk.alert_error) == (0.25, 0.0)
    assert risk.views["paper"].accuracy == 0.8
    assert headline(tmp_path / "kitti", "kitti") == {
        "ade_lstm": 0.2, "ade_cv": 0.3, "fde_lstm": 0.3, "fde_cv": 0.5, "k": 4,
        "cluster_method": "sc", "silhouette": 0.41, "svm_all_kernel": "cubic",
        "svm_all_accuracy": 0.9, "svm_ttc_kernel": "linear", "svm_ttc_accuracy": 0.7,
        "risk_accuracy": 0.75, "dangerous_error": 0.25, "alert_error": 0.0,
    }  # fmt: skip


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({**RISK, "accuracy": "0.9"}, "key 'kitti.accuracy': expected a number, got str"),
        ({**RISK, "accuracy": True}, "key 'kitti.accuracy': expected a number, got bool"),
        ({**RISK, "error": {"Dangerous": "low"}}, "key 'kitti.error.Dangerous'"),
        ({**RISK, "error": [0.1]}, "key 'kitti.error': expected an object"),
    ],
    ids=["string", "boolean", "string-miss-rate", "list-error"],
)
def test_a_number_of_the_wrong_type_is_an_error_naming_file_and_key(tmp_path, entry, message):
    path = _part(tmp_path, "kitti", "risk", entry)
    with pytest.raises(InputError, match=message) as info:
        read_risk(path)
    assert str(info.value).startswith(str(path))


def test_curves_must_follow_the_horizons(tmp_path):
    path = _part(tmp_path, "kitti", "trajectory", {**TRAJ, "t_pred_study": [1, 3]})
    with pytest.raises(InputError, match=r"curves of \[3\] values for 2 horizons"):
        read_trajectory(path)


def test_merge_keeps_the_params_order_and_refuses_a_foreign_key(tmp_path):
    parts = tmp_path / "parts"
    for ds in ("vci-dut", "kitti"):
        _part(parts, ds, "risk", RISK)
    (written,) = merge_metrics(["kitti", "vci-dut"], parts, tmp_path / "out", ["risk"])
    assert list(json.loads(written.read_text())) == ["kitti", "vci-dut"]
    write_json({"other": RISK}, parts / "kitti" / "risk.json")
    with pytest.raises(InputError, match="expected the single top-level key 'kitti'"):
        merge_metrics(["kitti"], parts, tmp_path / "out", ["risk"])
    summary = write_summary("vci-dut", parts, tmp_path / "summary.json")
    assert json.loads(summary.read_text())["risk_accuracy"] == 0.75


# ----------------------------------------------------------------------------- import stage


def test_the_import_stage_refuses_a_folder_holding_other_files_and_deletes_nothing(tmp_path):
    """`-o data/interim` (the ingest's store) or `-o .` by mistake must not wipe a folder."""
    from prlp.config import Params
    from prlp.pipeline.sources import EXTERNAL
    from prlp.pipeline.stages import import_dataset

    (tmp_path / EXTERNAL / "kitti").mkdir(parents=True)
    out = tmp_path / "data" / "interim"
    out.mkdir(parents=True, exist_ok=True)
    (out / "manifest.parquet").write_bytes(b"the ingest's manifest")
    (out / "tracks.parquet").write_bytes(b"old")
    with pytest.raises(InputError, match=r"holds files this stage does not write \(manifest"):
        import_dataset("kitti", Params(), tmp_path, out)
    assert (out / "manifest.parquet").read_bytes() == b"the ingest's manifest"
    assert (out / "tracks.parquet").read_bytes() == b"old"
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(InputError, match="is a file, not the stage's output folder"):
        import_dataset("kitti", Params(), tmp_path, afile)
