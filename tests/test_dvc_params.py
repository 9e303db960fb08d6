"""params.yaml is complete and documented; dvc.yaml declares only existing params and every
module each stage's command runs (no "run dvc repro -f" after a code change); no measured speed
is a DVC output. No dvc run: these read the files and the code."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml

from prlp.config import flatten, load_params
from prlp.paths import REPO_ROOT
from prlp.pipeline.codedeps import covered, stage_code
from prlp.pipeline.params_check import params_gaps

PARAMS = REPO_ROOT / "params.yaml"
STAGES: dict[str, Any] = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]


def _body(stage: dict[str, Any]) -> dict[str, Any]:
    return stage.get("do", stage)


def _command(words: list[str]) -> Any:
    """The typer callback a ``prlp ...`` command line runs."""
    import typer.main

    from prlp.cli import app

    cmd: Any = typer.main.get_command(app)
    for word in words:
        sub = getattr(cmd, "commands", {})
        if word not in sub:
            break
        cmd = sub[word]
    assert cmd.callback is not None, f"`prlp {' '.join(words)}` is not a command"
    return cmd.callback


def test_every_key_of_params_yaml_is_present_and_commented() -> None:
    gaps = params_gaps(PARAMS)
    assert gaps == [], "params.yaml gaps:\n" + "\n".join(gaps)


def test_gaps_are_found(tmp_path: Path) -> None:
    path = tmp_path / "params.yaml"
    path.write_text("seed: 1\ntrajectory:\n  epochs: 3   # training epochs\n")
    gaps = params_gaps(path)
    assert "no comment: seed (line 1)" in gaps
    assert "missing: trajectory.t_pred (default 5)" in gaps
    assert not any("trajectory.epochs" in g for g in gaps)


def test_dvc_yaml_declares_only_existing_params() -> None:
    keys = set(flatten(load_params(PARAMS)))
    sections = {k.rsplit(".", i)[0] for k in keys for i in range(k.count(".") + 1)}
    for name, stage in STAGES.items():
        for key in _body(stage).get("params", []):
            assert isinstance(key, str) and key in sections, f"{name}: unknown param {key!r}"


@pytest.mark.parametrize("name", sorted(STAGES))
def test_every_module_a_stage_runs_is_a_dependency(name: str) -> None:
    body = _body(STAGES[name])
    words = shlex.split(body["cmd"])
    assert words[0] == "prlp", f"{name}: stages run the prlp CLI, got {words[0]!r}"
    callback = _command(words[1:])
    code = stage_code(callback.__module__, callback.__name__)
    deps = [str(d) for d in body["deps"]]
    missing = sorted(f for f in code if not covered(f, deps))
    assert missing == [], f"{name}: runs code it does not depend on: {missing}"
    assert "prlp/cli.py" in code and "prlp/config.py" in code  # the check sees the CLI's files


def test_code_check_follows_lazy_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "prlp"
    (pkg / "commands").mkdir(parents=True)
    (pkg / "lazy").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "cli.py").write_text("from prlp.commands import run\n")
    (pkg / "commands" / "__init__.py").write_text("")
    (pkg / "commands" / "run.py").write_text(
        "import typer\n\ndef go():\n    from prlp.lazy import thing\n\ndef other():\n"
        "    import prlp.unused\n"
    )
    (pkg / "lazy" / "__init__.py").write_text("def __getattr__(name):\n    return name\n")
    (pkg / "lazy" / "deep.py").write_text("from prlp import helper\n")
    (pkg / "helper.py").write_text("")
    (pkg / "unused.py").write_text("")
    code = stage_code("prlp.commands.run", "go", tmp_path)
    assert "prlp/lazy/deep.py" in code and "prlp/helper.py" in code
    assert "prlp/unused.py" not in code  # another command's imports are not this stage's
    assert not covered("prlp/helper.py", ["prlp/help"])
    assert covered("prlp/lazy/deep.py", ["prlp/lazy"])


def test_no_measured_speed_is_a_dvc_output() -> None:
    text = (REPO_ROOT / "dvc.yaml").read_text()
    body = text[text.index("stages:") :]
    declared = [line for line in body.splitlines() if not line.lstrip().startswith("#")]
    assert not any("metrics/speed" in line for line in declared)
