"""``prlp registry log | promote | regate | show`` on the default sqlite store: exit codes, audit.

Every command runs as a real subprocess against a real sqlite MLflow store (the default store
when no server is configured); the exit codes are the contract of :mod:`prlp.errors`: 0 done,
1 failed (missing input), 3 the gate rejected the candidate.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from test_registry_support import REPO, make_predictor, risk_metrics, write_metrics_dir

from prlp.errors import EXIT_ERROR, EXIT_REJECTED

PRLP = [sys.executable, "-m", "prlp.cli"]


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("registry-cli")
    pred, _ = make_predictor(lstm=False)
    params = root / "params.yaml"
    params.write_text("mlflow:\n  retries: 0\n  backoff_s: 0.05\n")
    return {
        "root": root,
        "predictor": pred.save(root / "predictor"),
        "params": params,
        "uri": f"sqlite:///{root / 'mlflow.db'}",
        "good": write_metrics_dir(root / "good", risk_metrics(0.01, 0.05, 0.95)),
        "bad": write_metrics_dir(root / "bad", risk_metrics(0.30, 0.05, 0.95)),
        "unnamed": write_metrics_dir(root / "unnamed", risk_metrics(0.0, 0.0, 0.99), False),
    }


def prlp(
    project: dict, *args: str, user: str = "tester", params: object = None
) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "MLFLOW_TRACKING_URI": project["uri"],
        "PRLP_HOME": str(project["root"] / "home"),
        "PRLP_USER": user,
        "COLUMNS": "250",
    }
    cmd = [*PRLP, "registry", *args, "--params", str(params or project["params"])]
    return subprocess.run(
        cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300, check=False
    )


def client(project: dict):
    from mlflow import MlflowClient

    return MlflowClient(tracking_uri=project["uri"], registry_uri=project["uri"])


def log(project: dict, metrics: str) -> subprocess.CompletedProcess:
    return prlp(
        project, "log", "--metrics-dir", str(project[metrics]),
        "--predictor-dir", str(project["predictor"]),
    )  # fmt: skip


def test_registry_commands_exit_codes_show_and_an_audited_regate(project, tmp_path):
    # a missing metrics folder is an error, not an empty run
    missing = prlp(project, "log", "--metrics-dir", str(tmp_path / "nope"))
    assert missing.returncode == EXIT_ERROR, missing.stdout + missing.stderr
    assert "nope: no such metrics folder" in missing.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    assert prlp(project, "log", "--metrics-dir", str(empty)).returncode == EXIT_ERROR

    first = log(project, "good")
    assert first.returncode == 0, first.stderr
    assert "prlp-risk version 1: promoted" in first.stdout

    # show on the sqlite store once an alias is set (mv.version is an int there)
    shown = prlp(project, "show")
    assert shown.returncode == 0, shown.stderr
    assert "Traceback" not in shown.stderr and "NotRenderableError" not in shown.stderr
    champion_rows = [ln for ln in shown.stdout.splitlines() if "prlp-risk " in ln and "champ" in ln]
    assert champion_rows and " 1 " in champion_rows[0], shown.stdout

    rejected = log(project, "bad")
    assert rejected.returncode == EXIT_REJECTED, rejected.stdout + rejected.stderr
    assert "prlp-risk version 2: rejected" in rejected.stdout
    again = prlp(project, "promote", "--version", "2")
    assert again.returncode == EXIT_REJECTED and "rejected" in again.stdout
    unnamed = log(project, "unnamed")
    assert unnamed.returncode == EXIT_REJECTED and "names not confirmed" in unnamed.stdout

    # a champion whose recorded numbers are impossible (promoted before range checks) jams the
    # gate: even a perfect candidate is rejected, until an operator re-gates with a reason
    mlflow = client(project)
    jam = json.loads(mlflow.get_model_version("prlp-risk", "1").tags["prlp.gate.metrics"])
    jam["datasets"]["kitti"]["accuracy"] = 5.0
    mlflow.set_model_version_tag("prlp-risk", "1", "prlp.gate.metrics", json.dumps(jam))
    blocked = log(project, "good")
    assert blocked.returncode == EXIT_REJECTED, blocked.stdout + blocked.stderr
    assert "champion 1 has invalid recorded numbers on kitti" in blocked.stdout
    short = prlp(project, "regate", "--version", "4", "--reason", "bad")
    assert short.returncode == EXIT_ERROR and "at least 10 characters" in short.stderr
    regated = prlp(
        project, "regate", "--version", "4", "--reason", "v1 accuracy 5.0 is a logging bug",
        user="alice",
    )  # fmt: skip
    assert regated.returncode == 0, regated.stdout + regated.stderr
    assert "prlp-risk version 4: promoted: re-gate" in regated.stdout
    assert mlflow.get_model_version_by_alias("prlp-risk", "champion").version in (4, "4")
    tags = mlflow.get_model_version("prlp-risk", "4").tags
    assert tags["prlp.gate.mode"] == "regate"
    assert tags["prlp.gate.regate.reason"] == "v1 accuracy 5.0 is a logging bug"
    assert tags["prlp.gate.regate.by"].startswith("alice@")
    assert tags["prlp.gate.regate.champion_before"] == "1"
    assert "alice@" in mlflow.get_model_version("prlp-risk", "1").tags["prlp.gate.superseded_by"]
    assert "alice@" in mlflow.get_registered_model("prlp-risk").tags["prlp.gate.regate.last"]
    # the replaced champion's numbers were untrusted: it is no longer served, even by number
    from prlp.config import MlflowParams
    from prlp.errors import UnsafeModelError
    from prlp.registry.serving import promoted_version

    with pytest.raises(UnsafeModelError, match="replaced by an audited re-gate"):
        promoted_version(mlflow, "models:/prlp-risk/1", MlflowParams(retries=0), number="1")
    served = promoted_version(mlflow, "models:/prlp-risk/4", MlflowParams(retries=0), number="4")
    assert str(served.version) == "4"
    run_tags = mlflow.get_run(tags["prlp.run_id"]).data.tags
    assert run_tags["prlp.gate.regate.reason"] == "v1 accuracy 5.0 is a logging bug"
    # a re-gate keeps every absolute rule: the rejected version stays rejected
    still = prlp(project, "regate", "--version", "2", "--reason", "try the rejected one too")
    assert still.returncode == EXIT_REJECTED and "Dangerous miss rate" in still.stdout
    shown = prlp(project, "show")
    assert shown.returncode == 0 and "(re-gate)" in shown.stdout, shown.stdout + shown.stderr


def test_bad_arguments_exit_non_zero(project):
    both = prlp(project, "promote", "--version", "1", "--run-id", "0" * 32)
    assert both.returncode == EXIT_ERROR and "exactly one of" in both.stderr
    injected = prlp(project, "promote", "--run-id", "x' or name='y")
    assert injected.returncode == EXIT_ERROR and "not an MLflow run id" in injected.stderr
    usage = prlp(project, "promote", "--no-such-option")
    assert usage.returncode == 2
    missing = prlp(project, "promote", "--version", "999")
    assert missing.returncode == EXIT_ERROR, missing.stderr
    assert missing.stderr.strip() == "prlp: error: --version 999: prlp-risk has no such version"


def test_the_champion_is_rechecked_and_an_older_version_needs_a_regate(project, tmp_path):
    """Runs after the regate above (champion: version 4)."""
    mlflow = client(project)
    champion = str(mlflow.get_model_version_by_alias("prlp-risk", "champion").version)
    before = mlflow.get_model_version("prlp-risk", champion).tags
    tight = tmp_path / "tight.yaml"
    tight.write_text(project["params"].read_text() + "gate:\n  max_dangerous_error: 0.0001\n")
    failed = prlp(project, "promote", "--version", champion, params=tight)
    assert failed.returncode == EXIT_REJECTED, failed.stdout + failed.stderr
    assert "is already champion and no longer meets the rules" in failed.stdout
    # a champion that fails its re-check is not served until it passes one again
    from prlp.config import MlflowParams
    from prlp.errors import UnsafeModelError
    from prlp.registry.serving import promoted_version

    at = "models:/prlp-risk@champion"
    with pytest.raises(UnsafeModelError, match="failed its re-check"):
        promoted_version(mlflow, at, MlflowParams(retries=0), alias="champion")
    ok = prlp(project, "promote", "--version", champion)
    assert ok.returncode == 0 and "still meets every rule" in ok.stdout, ok.stdout + ok.stderr
    assert str(promoted_version(mlflow, at, MlflowParams(retries=0), alias="champion").version) == (
        champion
    )
    after = mlflow.get_model_version("prlp-risk", champion).tags
    for key in ("prlp.gate.reason", "prlp.gate.mode", "prlp.gate.champion_before"):
        assert after.get(key) == before.get(key), key  # the original decision is kept
    assert after["prlp.gate.recheck.decision"] == "promoted"
    older = prlp(project, "promote", "--version", "2")
    assert older.returncode == EXIT_REJECTED, older.stdout + older.stderr
    assert f"older than champion {champion}: a rollback is an audited re-gate" in older.stdout
    replaced = prlp(project, "promote", "--version", "1")  # the champion a re-gate replaced
    assert replaced.returncode == EXIT_REJECTED, replaced.stdout + replaced.stderr
    assert "replaced by an audited re-gate" in replaced.stdout
    assert "only another re-gate (prlp registry regate) can promote it again" in replaced.stdout
    # the rules a version was registered under can be tightened (above), never loosened
    lax = tmp_path / "lax.yaml"
    lax.write_text(
        project["params"].read_text() + "gate:\n  max_dangerous_error: 1.0\n  min_accuracy: 0.0\n"
    )
    untouched = mlflow.get_model_version("prlp-risk", "2").tags
    loosened = prlp(project, "promote", "--version", "2", params=lax)
    assert loosened.returncode == EXIT_ERROR, loosened.stdout + loosened.stderr
    assert "loosen max_dangerous_error 0.05 -> 1.0; min_accuracy 0.5 -> 0.0" in loosened.stderr
    assert mlflow.get_model_version("prlp-risk", "2").tags == untouched  # refused before writes
    assert str(mlflow.get_model_version_by_alias("prlp-risk", "champion").version) == champion
    for bad in ("01", "\u0663", "9" * 30):
        done = prlp(project, "promote", "--version", bad)
        assert done.returncode == EXIT_ERROR and "not a model version number" in done.stderr


def test_metrics_of_another_model_are_refused(project, tmp_path):
    """The predictor predicts 3 frames; metrics of a 5-frame run describe another model."""
    other = write_metrics_dir(tmp_path / "other", risk_metrics(0.01, 0.05, 0.95))
    study = json.loads((other / "trajectory.json").read_text())
    for entry in study.values():
        entry["t_pred"] = 5
    (other / "trajectory.json").write_text(json.dumps(study))
    done = prlp(
        project, "log", "--metrics-dir", str(other), "--predictor-dir", str(project["predictor"])
    )
    assert done.returncode == EXIT_ERROR, done.stdout + done.stderr
    assert "5-frame horizon" in done.stderr and "metrics of another model" in done.stderr


@pytest.mark.parametrize(
    ("key", "value", "served"), [("trajectory", "lstm", "'cv'"), ("kernel", "cubic", "'gaussian'")]
)
def test_metrics_that_scored_another_trajectory_model_or_kernel_are_refused(
    project, tmp_path, key, value, served
):
    """`risk.trajectory: lstm` (or another kernel) evaluates a model the predictor does not
    serve: the gate must not judge the served model on those numbers."""
    other = write_metrics_dir(tmp_path / key, risk_metrics(0.01, 0.05, 0.95))
    risk = json.loads((other / "risk.json").read_text())
    risk["kitti"][key] = value  # the registered dataset (the first of params.datasets)
    (other / "risk.json").write_text(json.dumps(risk))
    args = ["log", "--metrics-dir", str(other), "--predictor-dir", str(project["predictor"])]
    done = prlp(project, *args)
    assert done.returncode == EXIT_ERROR, done.stdout + done.stderr
    assert "kitti: the end-to-end evaluation scored" in done.stderr
    assert f"{value!r} but" in done.stderr and f"serves {served}" in done.stderr
    # registered as vci-dut's model, the kitti entry is another model's: no objection
    from prlp.registry.candidate import CandidateMetrics, check_same_model

    check_same_model(CandidateMetrics.load(other), project["predictor"], "vci-dut")


def test_a_version_whose_run_was_deleted_is_refused_before_anything_moves(project):
    mlflow = client(project)
    champion = str(mlflow.get_model_version_by_alias("prlp-risk", "champion").version)
    assert log(project, "bad").returncode == EXIT_REJECTED
    newest = max(mlflow.search_model_versions("name='prlp-risk'"), key=lambda v: int(v.version))
    mlflow.delete_run(newest.run_id)
    done = prlp(project, "promote", "--version", str(newest.version))
    assert done.returncode == EXIT_ERROR and "restore it" in done.stderr, done.stderr
    assert str(mlflow.get_model_version_by_alias("prlp-risk", "champion").version) == champion


PROBE = """
import sys, typer
from prlp import cli

@cli.app.command("exit-probe", hidden=True)
def probe(code: int, how: str) -> int:
    if how == "exit":
        raise typer.Exit(code)
    if how == "system":
        raise SystemExit(code)
    return code

sys.exit(cli.run(sys.argv[1:]))
"""


@pytest.mark.parametrize("how", ["exit", "system", "return"])
@pytest.mark.parametrize("code", [0, 3, 4])
def test_cli_main_exits_with_the_code_a_command_returns_or_raises(how, code):
    """``app(standalone_mode=False)`` returns typer.Exit's code: it must reach the shell."""
    done = subprocess.run(
        [sys.executable, "-c", PROBE, "exit-probe", str(code), how],
        capture_output=True, text=True, timeout=120, cwd=REPO,
    )  # fmt: skip
    assert done.returncode == code, done.stderr


def test_a_version_is_registered_under_the_project_rules_not_a_handed_file(project, tmp_path):
    """In a DVC project, `registry log` refuses a params file whose gate differs from its own."""
    root = tmp_path / "proj"
    root.mkdir()
    (root / "params.yaml").write_text(project["params"].read_text())
    (root / "dvc.lock").write_text("schema: '2.0'\nstages: {}\n")
    lax = root / "lax.yaml"
    lax.write_text(project["params"].read_text() + "gate:\n  max_alert_error: 0.9\n")
    env = {**os.environ, "MLFLOW_TRACKING_URI": project["uri"], "PRLP_HOME": str(root / "home")}
    args = ["registry", "log", "--metrics-dir", str(project["good"])]
    done = subprocess.run(
        [*PRLP, *args, "--predictor-dir", str(project["predictor"]), "--params", str(lax)],
        cwd=root, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == EXIT_ERROR, done.stdout + done.stderr
    assert "lax.yaml: its gate rules or datasets differ from the project's params.yaml" in (
        done.stderr
    )
    assert not (root / "home").exists()  # refused before a run was created
