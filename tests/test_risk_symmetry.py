"""Mirror-symmetric state embedding: a left/right mirrored pair of states gets the same level."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from prlp.config import ClassifierParams, ClusteringParams, NamingParams
from prlp.features.kinematics import time_to_collision
from prlp.predictor import RiskPredictor
from prlp.risk.classifier import LevelClassifier
from prlp.risk.definition import read_definition
from prlp.risk.level_model import fit_level_model
from prlp.risk.levels import discover_levels
from prlp.risk.naming import STATE_COLUMNS, closing_speed
from prlp.risk.symmetry import embed_states, mirror_canonical
from prlp.risk.synthetic import crossing_features
from prlp.risk.training import classifier_study, fit_classifier
from prlp.trajectory import ConstantVelocityPredictor

MIRRORED = ClusteringParams(
    k_min=4, k_max=4, method="kpca_kmc", stability_resamples=0, mirror_symmetric=True
)
MIRROR_COLUMNS = ("y", "vy", "y_c", "vy_c", "ego_yaw_rate")


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def _mirror_states(states: np.ndarray) -> np.ndarray:
    out = np.array(states, dtype=float)
    out[:, [1, 3]] *= -1.0
    return out


def _mirror_table(features: pd.DataFrame) -> pd.DataFrame:
    out = features.copy()
    for column in MIRROR_COLUMNS:
        out[column] = -out[column]
    return out


@pytest.fixture(scope="module")
def features() -> pd.DataFrame:
    return crossing_features(50, frames=20, seed=11)


@pytest.fixture(scope="module")
def states(features: pd.DataFrame) -> np.ndarray:
    return features[list(STATE_COLUMNS)].to_numpy(dtype=float)


def test_canonical_state_is_shared_by_a_mirrored_pair_and_keeps_the_risk_quantities() -> None:
    rng = np.random.default_rng(0)
    s = rng.normal(size=(200, 5)) * [10, 5, 2, 1, 3] + [15, 0, -2, 0, 6]
    canon = mirror_canonical(s, STATE_COLUMNS)
    np.testing.assert_array_equal(canon, mirror_canonical(_mirror_states(s), STATE_COLUMNS))
    np.testing.assert_array_equal(canon, mirror_canonical(canon, STATE_COLUMNS))  # idempotent
    assert (canon[:, 1] >= 0).all()
    np.testing.assert_allclose(np.hypot(canon[:, 0], canon[:, 1]), np.hypot(s[:, 0], s[:, 1]))
    np.testing.assert_allclose(closing_speed(canon), closing_speed(s))
    np.testing.assert_array_equal(canon[:, [0, 2, 4]], s[:, [0, 2, 4]])
    # lateral velocity away from the path is positive on both sides
    away = np.array([[10.0, 3.0, 0.0, 1.0, 10.0], [10.0, -3.0, 0.0, -1.0, 10.0]])
    assert mirror_canonical(away, STATE_COLUMNS)[:, 3].tolist() == [1.0, 1.0]


def test_embedding_off_is_the_raw_state_and_ttc_alone_is_invariant() -> None:
    s = np.array([[5.0, -2.0, -1.0, 0.5, 3.0]])
    np.testing.assert_array_equal(embed_states(s, STATE_COLUMNS, False), s)
    np.testing.assert_array_equal(embed_states(s[:, 4:5], ("ttc",), True), s[:, 4:5])
    with pytest.raises(ValueError, match="need y"):
        mirror_canonical(s[:, 2:4], ("vx", "vy"))


def test_level_model_gives_a_mirrored_pair_the_same_level(states: np.ndarray) -> None:
    model = fit_level_model(states, MIRRORED, 4, "kpca_kmc", 0, NamingParams())
    assert model.mirror and (model.centroids[:, 1] >= 0).all()
    np.testing.assert_array_equal(model.predict(states), model.predict(_mirror_states(states)))
    # the same states mirrored before fitting give the same levels (the fit only sees |y|)
    again = fit_level_model(_mirror_states(states), MIRRORED, 4, "kpca_kmc", 0, NamingParams())
    np.testing.assert_array_equal(again.predict(states), model.predict(states))


def test_discovery_records_the_embedding_in_the_definition(features: pd.DataFrame) -> None:
    found = discover_levels(features, MIRRORED, seed=0, naming=NamingParams())
    desc = found.describe()
    assert desc["mirror_symmetric"] is True and "mirror-canonical" in desc["state_frame"]
    assert all(level["y"] >= 0 for level in desc["levels"].values())
    definition = read_definition({"definition": found.definition("synthetic")})
    assert definition["mirror_symmetric"] is True
    raw = discover_levels(
        features, MIRRORED.model_copy(update={"mirror_symmetric": False}), 0, naming=NamingParams()
    )
    assert raw.definition()["mirror_symmetric"] is False
    assert raw.definition()["version"] != found.definition()["version"]
    # the mirrored fleet gives the same levels, state by state
    mirrored = discover_levels(_mirror_table(features), MIRRORED, seed=0, naming=NamingParams())
    assert mirrored.labels["level"].tolist() == found.labels["level"].tolist()
    # a re-clustering aligned to the mirror-canonical definition keeps its names
    again = discover_levels(features, MIRRORED, 0, reference=definition, naming=NamingParams())
    assert again.names["all"] == found.names["all"]


@pytest.mark.parametrize("kernel", ["cubic", "gaussian"])
def test_classifier_gives_a_mirrored_pair_the_same_level_after_a_round_trip(
    tmp_path: Path, states: np.ndarray, kernel: str
) -> None:
    levels = fit_level_model(states, MIRRORED, 4, "kpca_kmc", 0).predict(states).astype(str)
    phi = fit_classifier(
        states, levels, kernel, ClassifierParams(folds=3), 0, STATE_COLUMNS, platt=True,
        mirror=True,
    )  # fmt: skip
    mirrored = _mirror_states(states)
    np.testing.assert_array_equal(phi.predict(states), phi.predict(mirrored))
    np.testing.assert_allclose(phi.predict_proba(states), phi.predict_proba(mirrored))
    phi.save(tmp_path, "phi_all")
    loaded = LevelClassifier.load(tmp_path, "phi_all")
    assert loaded.mirror
    np.testing.assert_array_equal(loaded.predict(mirrored), phi.predict(states))


def test_classifier_study_embeds_like_its_final_fit(states: np.ndarray) -> None:
    levels = fit_level_model(states, MIRRORED, 4, "kpca_kmc", 0).predict(states).astype(str)
    params = ClassifierParams(kernels=["linear"], folds=3, speed_rows=1000)
    _, best, phi = classifier_study(states, levels, params, 0, STATE_COLUMNS, mirror=True)
    assert best == "linear" and phi.mirror
    np.testing.assert_array_equal(phi.predict(states), phi.predict(_mirror_states(states)))


def test_predictor_serves_a_mirrored_scene_the_same_level_sequences(
    tmp_path: Path, features: pd.DataFrame, states: np.ndarray
) -> None:
    levels = fit_level_model(states, MIRRORED, 4, "kpca_kmc", 0).predict(states).astype(str)
    phi = fit_classifier(
        states, levels, "cubic", ClassifierParams(folds=3), 0, STATE_COLUMNS, platt=True,
        mirror=True,
    )  # fmt: skip
    RiskPredictor(ConstantVelocityPredictor(t_pred=5, fps=6.5), phi).save(tmp_path / "p")
    predictor = RiskPredictor.load(tmp_path / "p")
    risk = predictor.predict(features)
    twin = predictor.predict(_mirror_table(features))
    np.testing.assert_allclose(twin["y"], -risk["y"], atol=1e-9)
    np.testing.assert_allclose(
        twin["ttc"], time_to_collision(risk.x, risk.y, risk.vx, risk.vy, 10.0), atol=1e-9
    )
    assert twin["level"].tolist() == risk["level"].tolist()
