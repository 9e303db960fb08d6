"""The nightly's "is there anything to retrain?" question, asked of a real DVC pipeline.

A scratch git + DVC project with the platform's shape: an ``always_changed`` stage that writes a
marker of data outside the repository (as ``sources`` does) and a stage below it that reads the
marker (as ``import`` does).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flows.versioning import pipeline_changed

DVC_YAML = """\
stages:
  sources:
    cmd: {python} -c "import shutil; shutil.copy('../outside.txt', 'marker.txt')"
    always_changed: true
    outs:
      - marker.txt:
          cache: false
  imported:
    cmd: {python} -c "import shutil; shutil.copy('marker.txt', 'table.txt')"
    deps:
      - marker.txt
    outs:
      - table.txt
"""


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "project"
    root.mkdir()
    (tmp_path / "outside.txt").write_text("drive 1\n")
    monkeypatch.setenv("DVC_NO_ANALYTICS", "1")
    monkeypatch.setenv("DVC_SITE_CACHE_DIR", str(tmp_path / "dvc-site"))
    env = {**os.environ}
    for args in (["git", "init", "-q"], [sys.executable, "-m", "dvc", "init", "-q"]):
        subprocess.run(args, cwd=root, env=env, check=True, capture_output=True)
    (root / "dvc.yaml").write_text(DVC_YAML.format(python=sys.executable))
    subprocess.run(
        [sys.executable, "-m", "dvc", "repro", "-q"], cwd=root, env=env, check=True,
        capture_output=True,
    )  # fmt: skip
    return root


def test_an_always_changed_source_alone_is_not_a_change(project: Path) -> None:
    assert not pipeline_changed(project)  # nothing new: the nightly skips the retrain


def test_new_data_behind_a_source_link_is_a_change(project: Path) -> None:
    (project.parent / "outside.txt").write_text("drive 1\ndrive 2\n")
    assert pipeline_changed(project)  # seen only once the source's marker is rewritten


def test_a_data_file_out_of_date_is_no_stage(project: Path) -> None:
    """``data.dvc`` changed (bags moved, not yet ``dvc add``-ed): not a pipeline stage."""
    from flows.versioning import stale_stages
    from prlp.pipeline.runner import run_dvc

    (project / "data.txt").write_text("v1\n")
    run_dvc(["add", "-q", "data.txt"], project)
    (project / "data.txt").write_text("v2\n")
    assert "data.txt.dvc" in run_dvc(["status", "--json"], project).stdout
    assert stale_stages(project) == [] and not pipeline_changed(project)


def test_a_changed_stage_is_a_change(project: Path) -> None:
    (project / "table.txt").unlink()
    assert pipeline_changed(project)


def test_a_targeted_retrain_that_leaves_a_stage_stale_registers_nothing(
    project: Path, prefect_harness
) -> None:
    """``--target sources`` after new data: the import below is stale, so the metrics and the
    predictor would be the old run's; the flow fails naming it instead of registering."""
    from flows.retrain import retrain
    from prlp.errors import PRLPError

    (project.parent / "outside.txt").write_text("drive 1\ndrive 2\n")
    with pytest.raises(PRLPError, match="stage\\(s\\) imported are out of date"):
        retrain(str(project), targets=["sources"])


def test_a_retrain_refuses_params_the_pipeline_does_not_read(tmp_path: Path) -> None:
    """Another params file, or an override of what the stages or the gate read, would be
    logged and gated as if it had built the models."""
    from flows.project import retrain_params
    from prlp.errors import ConfigError

    (tmp_path / "params.yaml").write_text("seed: 1\n")
    (tmp_path / "other.yaml").write_text("seed: 2\n")
    with pytest.raises(ConfigError, match="dvc exp run") as info:
        retrain_params(tmp_path, str(tmp_path / "other.yaml"))
    assert "other.yaml" in str(info.value)
    with pytest.raises(ConfigError, match=r"gate\.max_dangerous_error, seed"):
        retrain_params(tmp_path, None, {"seed": 3, "gate.max_dangerous_error": 1.0})
    ok = retrain_params(tmp_path, str(tmp_path / "params.yaml"), {"mlflow.experiment": "x"})
    assert ok.seed == 1 and ok.mlflow.experiment == "x"


def test_a_flow_waits_for_the_lock_of_another_dvc_command(project: Path) -> None:
    """An ingest's ``dvc add`` while a retrain holds the repository lock: it waits, not fails."""
    import threading

    from dvc.lock import Lock

    from flows.versioning import dvc
    from prlp.pipeline.runner import CommandError, run_dvc

    held = Lock(str(project / ".dvc" / "tmp" / "lock"))  # DVC's own repository lock
    held.lock()
    try:
        with pytest.raises(CommandError, match="Unable to acquire lock"):
            run_dvc(["status"], project)  # plain dvc gives up at once
        done: list[str] = []
        waiting = threading.Thread(target=lambda: done.append(dvc(["status", "--json"], project)))
        waiting.start()
        waiting.join(timeout=12)  # plain dvc retries for about 3 s, then fails
        assert waiting.is_alive() and not done  # still waiting while the lock is held
    finally:
        held.unlock()
    waiting.join()
    assert done and "imported" not in done[0]
