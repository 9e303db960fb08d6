"""``prlp demo`` end to end (tiny settings), the CLI's help pages and its one-line errors."""

from __future__ import annotations

import os
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from process_group import run_group

PRLP = Path(sys.executable).parent / "prlp"

TINY = (
    "trajectory.epochs=1",
    "trajectory.min_steps=20",
    "trajectory.folds=2",
    "trajectory.hidden_size=8",
    "trajectory.t_pred_study=[1,3,5]",
    "risk.folds=2",
    "risk.trajectory=served",
    "risk.classifier.folds=2",
    "risk.classifier.kernels=[linear,gaussian]",
    "risk.classifier.speed_rows=1000",
    "risk.clustering.k_max=5",
)
"""Overrides that keep the whole demo to a few minutes (the method, on a tiny study)."""


def _env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    for key in ("MLFLOW_TRACKING_URI", "PREFECT_API_URL", "PREFECT_HOME", "PRLP_HOME"):
        env.pop(key, None)
    env["COLUMNS"] = "160"
    env["DVC_SITE_CACHE_DIR"] = str(tmp_path / "dvc-site-cache")
    return env


def _commands(group, prefix=()):  # type: ignore[no-untyped-def]
    """Every command path of a click group, groups included."""
    yield prefix
    for name, command in sorted(getattr(group, "commands", {}).items()):
        yield from _commands(command, (*prefix, name))


def test_help_of_every_command_completes() -> None:
    import typer.main
    from typer.testing import CliRunner

    from prlp.cli import app

    root = typer.main.get_command(app)
    paths = list(_commands(root))
    assert ("demo",) in paths and ("predict",) in paths and len(paths) > 15
    runner = CliRunner()
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (path, result.output)
        assert "Usage" in result.output, path
        command = root
        for name in path:
            command = command.commands[name]  # type: ignore[attr-defined]
        assert (command.help or "").strip(), f"`prlp {' '.join(path)}` has no help text"
    # the real entry point too (a separate process: import cost, console script)
    proc = subprocess.run([str(PRLP), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "demo" in proc.stdout


def test_errors_are_one_line_and_debug_shows_the_traceback(tmp_path: Path) -> None:
    env = _env(tmp_path)
    args = ["demo", "--data", "nuscenes", str(tmp_path), "--workdir", str(tmp_path / "w")]
    proc = subprocess.run([str(PRLP), *args], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "prlp: error: --data 'nuscenes': expected kitti or vci (or vci-dut, vci-citr)"
    ]
    assert "Traceback" not in proc.stderr
    debug = subprocess.run(
        [str(PRLP), "--debug", *args], capture_output=True, text=True, env=env, timeout=60
    )
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "ConfigError" in debug.stderr
    # a bad params override fails before any work, naming the key
    proc = subprocess.run(
        [str(PRLP), "demo", "--workdir", str(tmp_path / "w"), "--set", "risk.folds=0"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert proc.returncode == 1 and "risk.folds" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    # a folder that is not a demo workspace is never deleted
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    proc = subprocess.run(
        [str(PRLP), "demo", "--workdir", str(tmp_path / "mine")],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert proc.returncode == 1 and "not a demo workspace" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"


def test_workspace_is_recreated_cleanly(tmp_path: Path, monkeypatch) -> None:
    from flows.demo.workspace import MARKER, prepare_workspace

    monkeypatch.setenv("DVC_SITE_CACHE_DIR", str(tmp_path / "dvc-site-cache"))
    root = prepare_workspace(tmp_path / "ws", {"datasets": ["bags"], "trajectory.epochs": 3})
    (root / "data" / "landing").mkdir(parents=True)
    (root / "data" / "landing" / "old.bag").write_bytes(b"stale")
    again = prepare_workspace(tmp_path / "ws", {"datasets": ["bags"]})
    assert again == root and (root / MARKER).exists()
    assert not (root / "data" / "landing" / "old.bag").exists()
    assert (root / ".dvc" / "config").exists() and (root / ".dvc" / "plots" / "ade.json").exists()
    assert "remote = demo" in (root / ".dvc" / "config").read_text()
    log = subprocess.run(["git", "log", "--oneline"], cwd=root, capture_output=True, text=True)
    assert log.stdout.count("\n") == 1
    import yaml

    params = yaml.safe_load((root / "params.yaml").read_text())
    assert params["datasets"] == ["bags"] and params["trajectory"]["epochs"] != 3
    from prlp.config import load_params

    load_params(root / "params.yaml")  # the written params validate


@pytest.mark.slow
def test_demo_two_nights_end_to_end(tmp_path: Path) -> None:
    """The whole demo: a 3-drive history, one bag a night + a truncated upload, tiny studies."""
    work = tmp_path / "demo"
    args = ["demo", "--workdir", str(work), "--history", "3", "--bags", "1", "--duration", "6"]
    for item in TINY:
        args += ["--set", item]
    env = {**_env(tmp_path), "COLUMNS": "250"}  # table cells on one line each
    proc = run_group([str(PRLP), *args], env=env, timeout=1500)
    out = proc.stdout
    assert proc.returncode == 0, out[-3000:] + proc.stderr[-3000:]
    assert "demo failed" not in out and "Traceback" not in out + proc.stderr
    assert re.search(r"✓ fleet history: 3 earlier drives", out)
    for night in (1, 2):
        for stage in ("nightly: ingest new bags", "dvc repro: features", "promotion gate"):
            assert re.search(rf"✓ night {night} · .*{re.escape(stage)}", out), (night, stage)
        assert re.search(rf"prlp demo · night {night} \(bags\)", out)
        assert re.search(rf"gate\s*│\s*prlp-risk v{night} (promoted|not promoted): \S", out)
    assert re.search(r"1 quarantined \(night1_upload_truncated\.bag", out)
    assert re.search(r"fleet history: 3 earlier drives already as tracks", out)
    ade = r"trajectory ADE@5 \(runtime\)\s*│\s*LSTM \d+\.\d+ m vs constant velocity \d+\.\d+ m"
    assert len(re.findall(ade, out)) == 2
    number = r"(\d\.\d{3}|n/a)"
    accuracy = rf"end-to-end accuracy\s*│\s*model {number} · constant velocity {number} · "
    assert len(re.findall(accuracy + rf"persistence {number}", out)) == 2
    assert len(re.findall(rf"Dangerous miss rate\s*│\s*model {number} \(gate < 0.05\)", out)) == 2
    assert re.search(r"champion\s*│\s*none → ", out)  # night 1 starts without a champion
    assert "risk levels (last night), in plain words" in out
    db = work / ".prlp" / "mlflow.db"
    lines = out.splitlines()
    mlflow = f"{PRLP.parent / 'mlflow'} ui --backend-store-uri sqlite:///{db}"
    assert f"MLflow UI: {mlflow} --host 127.0.0.1" in lines
    prefect = f"PREFECT_HOME={work / '.prlp' / 'prefect'} {PRLP.parent / 'prefect'} server start"
    assert f"Prefect UI: {prefect} --host 127.0.0.1" in lines
    assert f"HTML report: {work / 'reports' / 'report.html'}" in lines
    # two gated runs on the registry, two prlp-risk versions; the report opens for a reviewer
    with sqlite3.connect(db) as con:
        decisions = con.execute(
            "select value from tags where key = 'prlp.gate.decision'"
        ).fetchall()
        versions = con.execute("select name, version from model_versions").fetchall()
    assert len(decisions) >= 2
    assert {("prlp-risk", 1), ("prlp-risk", 2)} <= set(versions)
    page = (work / "reports" / "report.html").read_text()
    assert "id='safety'" in page and "https://" not in page
    assert (work / "predict" / "risk.parquet").exists()
