"""The pyfunc code bundle: an explicit list of core subpackages, and it is enough to serve.

The models are loaded with ``mlflow.pyfunc.load_model`` (what ``mlflow models serve`` does) in a
fresh process from which the installed (editable) prlp is hidden: only the bundled copy can be
imported, so a module missing from the list fails the test.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_registry_support import make_predictor

from prlp.registry.model_files import (
    BUNDLED_MODULES,
    BUNDLED_REGISTRY,
    BUNDLED_SUBPACKAGES,
    ModelParts,
    code_bundle,
    save_classifier_model,
    save_risk_model,
    save_trajectory_model,
)

NOT_BUNDLED = ("cli.py", "demo.py", "dvcutil.py", "predict.py")
NOT_BUNDLED_DIRS = (
    "commands",
    "bags",
    "perception",
    "sim",
    "datasets",
    "report",
    "pipeline",
    "metrics",
)


def test_the_bundle_holds_exactly_the_listed_core_modules(tmp_path):
    target = code_bundle(tmp_path)
    top = {p.name for p in target.glob("*.py")}
    assert top == set(BUNDLED_MODULES)
    dirs = {p.name for p in target.iterdir() if p.is_dir()}
    assert dirs == {*BUNDLED_SUBPACKAGES, "registry"}
    assert {p.name for p in (target / "registry").glob("*.py")} == set(BUNDLED_REGISTRY)
    assert not set(NOT_BUNDLED) & top and not set(NOT_BUNDLED_DIRS) & dirs
    assert not list(target.rglob("__pycache__"))
    for gate_side in ("gate.py", "promotion.py", "register.py", "tracking.py", "client.py"):
        assert not (target / "registry" / gate_side).exists()


SERVE = """
import sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path[:] = [p for p in sys.path if p not in ("", ".", sys.argv[4])]
import mlflow.pyfunc, pandas as pd
model = mlflow.pyfunc.load_model(sys.argv[1])
out = model.predict(pd.read_parquet(sys.argv[2]))
import prlp
assert prlp.__file__.startswith(sys.argv[1]), prlp.__file__
out.to_parquet(sys.argv[3])
"""


@pytest.fixture(scope="module")
def lstm(tmp_path_factory):
    root = tmp_path_factory.mktemp("bundle")
    pred, features = make_predictor(lstm=True)
    return pred, features, pred.save(root / "predictor"), root


def _serve(model: Path, features: pd.DataFrame, tmp_path: Path) -> pd.DataFrame:
    table, out = tmp_path / "in.parquet", tmp_path / "out.parquet"
    features.to_parquet(table)
    repo = str(Path(__file__).resolve().parents[1])
    done = subprocess.run(
        [sys.executable, "-c", SERVE, str(model), str(table), str(out), repo],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return pd.read_parquet(out)


def test_risk_model_serves_from_the_bundle_alone(lstm, tmp_path):
    pred, features, directory, _ = lstm
    model = tmp_path / "risk"
    save_risk_model(ModelParts.from_predictor_dir(directory), model)
    got = _serve(model, features, tmp_path)
    expected = pred.predict(features)
    assert len(got) == len(expected) > 0
    assert list(got["level"]) == list(expected["level"])
    np.testing.assert_allclose(got["p_dangerous"], expected["p_dangerous"], atol=1e-9)


def test_trajectory_model_serves_from_the_bundle_alone(lstm, tmp_path):
    _, features, directory, _ = lstm
    model = tmp_path / "trajectory"
    save_trajectory_model(directory / "trajectory.pt", model)
    got = _serve(model, features, tmp_path)
    assert list(got.columns) == ["track_id", "frame", "k", "x", "y"] and len(got) > 0
    assert np.isfinite(got[["x", "y"]].to_numpy()).all()


def test_classifier_model_serves_the_served_decision_from_the_bundle_alone(lstm, tmp_path):
    from prlp.risk.operating_point import OperatingPoint

    pred, features, _, _ = lstm
    phi = pred.phi_all
    states = pred.predict(features)[["x", "y", "vx", "vy", "ttc"]]
    plain = phi.predict(states.to_numpy())
    phi.set_operating_point(OperatingPoint(dangerous_bias=3.0, risky_bias=1.0))
    try:
        served = phi.predict(states.to_numpy())
        assert (served != plain).any()  # the offsets change decisions on these states
        model = tmp_path / "classifier"
        save_classifier_model(phi, model)
        got = _serve(model, states, tmp_path)
    finally:
        phi.set_operating_point(None)
    assert list(got["level"]) == list(served)
    assert {"p_dangerous", "p_alert"} <= set(got.columns)
