"""params.yaml is complete and documented, and dvc.yaml only declares keys it has (no dvc run)."""

from __future__ import annotations

from pathlib import Path

import yaml

from prlp.config import flatten, load_params
from prlp.dvcutil import params_gaps
from prlp.paths import REPO_ROOT

PARAMS = REPO_ROOT / "params.yaml"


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
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    for name, stage in stages.items():
        body = stage.get("do", stage)
        for key in body.get("params", []):
            assert isinstance(key, str) and key in sections, f"{name}: unknown param {key!r}"
