"""RiskPredictor: eq. 20 sequences, the risk schema, save/load round trips, a real-data check."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.config import ClassifierParams, ClusteringParams, FeatureParams, TrajectoryParams
from prlp.errors import InputError, SchemaError
from prlp.features.kinematics import time_to_collision
from prlp.predictor import RiskPredictor
from prlp.risk.levels import discover_levels
from prlp.risk.naming import STATE_COLUMNS
from prlp.risk.synthetic import crossing_features
from prlp.risk.training import fit_classifier
from prlp.schema import probability_column, validate
from prlp.trajectory import ConstantVelocityPredictor


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """One BLAS/OpenMP thread: spinning worker threads are many times slower on a busy machine."""
    with threadpool_limits(limits=1):
        yield


FAST_CLUSTERING = ClusteringParams(k_min=4, k_max=4, method="kpca_kmc", silhouette_sample=500)


@pytest.fixture(scope="module")
def setup() -> tuple[pd.DataFrame, RiskPredictor]:
    features = crossing_features(40, frames=20, seed=3)
    found = discover_levels(features, FAST_CLUSTERING, seed=0)
    states = features[list(STATE_COLUMNS)].to_numpy()
    phi = fit_classifier(
        states, found.labels["level"].to_numpy(), "cubic", ClassifierParams(folds=3), 0,
        STATE_COLUMNS, platt=True,
    )  # fmt: skip
    phi_ttc = fit_classifier(
        states[:, 4:5],
        found.labels["level_ttc"].to_numpy(),
        "linear",
        ClassifierParams(),
        0,
        ("ttc",),
    )
    predictor = RiskPredictor(ConstantVelocityPredictor(t_pred=5, fps=6.5), phi, phi_ttc)
    return features, predictor


def test_predict_gives_the_risk_table(setup: tuple[pd.DataFrame, RiskPredictor]) -> None:
    features, predictor = setup
    risk = predictor.predict(features)
    validate(risk, "risk")
    # 40 tracks of 20 frames: origins at positions 3..19 (min_obs 4), 5 horizons each
    assert len(risk) == 40 * 17 * 5
    assert set(risk.k) == {1, 2, 3, 4, 5}
    assert set(risk.level) <= set(LEVELS)
    proba = risk[[probability_column(level) for level in LEVELS]].to_numpy()
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, atol=1e-9)
    assert "level_ttc" in risk


@pytest.mark.parametrize(("view", "columns"), [("runtime", ["x_c", "y_c"]), ("paper", ["x", "y"])])
def test_predicted_states_follow_eqs_2_to_4(
    setup: tuple[pd.DataFrame, RiskPredictor], view: str, columns: list[str]
) -> None:
    features, fitted = setup
    predictor = RiskPredictor(fitted.trajectory, fitted.phi_all, view=view)
    track = features[features.track_id == features.track_id.iloc[0]].reset_index(drop=True)
    risk = predictor.predict(track)
    row = risk[(risk.frame == 10) & (risk.k == 1)].iloc[0]
    obs = track.set_index("frame")
    # constant velocity: first predicted step repeats the last observed step of the view
    step = obs.loc[10, columns].to_numpy(float) - obs.loc[9, columns].to_numpy(float)
    np.testing.assert_allclose([row.x, row.y], obs.loc[10, columns].to_numpy(float) + step)
    np.testing.assert_allclose([row.vx, row.vy], step * 6.5)
    assert row.ttc == pytest.approx(float(time_to_collision(row.x, row.y, row.vx, row.vy)))


def test_first_predicted_velocity_is_the_paths_own(
    setup: tuple[pd.DataFrame, RiskPredictor],
) -> None:
    features, predictor = setup
    track = features[features.track_id == features.track_id.iloc[0]]
    histories = [track[["x_c", "y_c"]].to_numpy(float)[: 6 + i] for i in range(4)]
    last = np.array([h[-1] for h in histories])
    states, levels, _, _ = predictor.predict_arrays(histories, last)
    # an observed position 0.3 m off the model's path does not turn into a 2 m/s velocity
    moved, moved_levels, _, _ = predictor.predict_arrays(histories, last + 0.3)
    np.testing.assert_array_equal(states, moved)
    np.testing.assert_array_equal(levels, moved_levels)
    np.testing.assert_allclose(states[:, 0, 2:4], states[:, 1, 2:4])  # v1 = v2 on a CV path


def test_runtime_view_ignores_the_whole_track_columns(
    setup: tuple[pd.DataFrame, RiskPredictor],
) -> None:
    features, predictor = setup
    assert predictor.view == "runtime"
    damaged = features.assign(x=features["x"] + 5.0, vx=0.0, ttc=1.0)
    sp, sp_damaged = predictor.predict_states(features), predictor.predict_states(damaged)
    np.testing.assert_array_equal(sp.states, sp_damaged.states)
    np.testing.assert_array_equal(sp.current, sp_damaged.current)
    paper = RiskPredictor(predictor.trajectory, predictor.phi_all, view="paper")
    assert not np.allclose(
        paper.predict_states(features).states, paper.predict_states(damaged).states
    )


def test_view_is_saved_and_a_missing_causal_column_is_named(
    tmp_path: Path, setup: tuple[pd.DataFrame, RiskPredictor]
) -> None:
    features, predictor = setup
    paper = RiskPredictor(predictor.trajectory, predictor.phi_all, view="paper")
    saved = paper.save(tmp_path / "p")
    assert json.loads((saved / "predictor.json").read_text())["view"] == "paper"
    with pytest.raises(InputError, match="'view' must be 'runtime'"):
        RiskPredictor.load(saved)  # whole-track smoothed inputs hold the future: never served
    with pytest.raises(SchemaError, match="x_c"):
        predictor.predict(features.drop(columns=["x_c"]))
    with pytest.raises(InputError, match="view"):
        RiskPredictor(predictor.trajectory, predictor.phi_all, view="future")


def test_save_load_round_trip_cv(tmp_path: Path, setup: tuple[pd.DataFrame, RiskPredictor]) -> None:
    features, predictor = setup
    predictor.save(tmp_path / "p")
    loaded = RiskPredictor.load(tmp_path / "p")
    pd.testing.assert_frame_equal(loaded.predict(features), predictor.predict(features))
    assert loaded.features == predictor.features  # the settings serving builds its inputs with


def test_features_at_another_rate_and_inconsistent_settings_are_refused(
    setup: tuple[pd.DataFrame, RiskPredictor],
) -> None:
    features, predictor = setup
    faster = features.assign(t=features["t"] * 6.5 / 10.0)  # the same rows at 10 fps
    with pytest.raises(InputError, match=r"at 10 fps but the model was trained at 6\.5 fps"):
        predictor.predict(faster)
    with pytest.raises(InputError, match="differ from the model's"):
        RiskPredictor(predictor.trajectory, predictor.phi_all, features=FeatureParams(fps=10.0))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda c: c.pop("trajectory"), "'trajectory' must be 'lstm' or 'cv'"),
        (lambda c: c.update(min_obs="x"), "'min_obs' must be an integer >= 1"),
        (lambda c: c.update(ttc_cap_s=None), "'ttc_cap_s' must be a positive number"),
        (lambda c: c.update(t_pred="x"), "'t_pred' must be an integer >= 1"),
        (lambda c: c.update(levels=["Safe", "Risky"]), "'levels' must be"),
        (lambda c: c.update(max_obs=1, min_obs=4), "'max_obs' must be an integer >= min_obs"),
        (lambda c: c.pop("view"), "'view' must be 'runtime'"),
        (lambda c: c.pop("features"), "'features' must be the feature settings"),
        (lambda c: c["features"].update(fps=-1), "'features.fps'"),
        (lambda c: c["features"].update(window=3), "'features.window'"),
    ],
)
def test_a_malformed_predictor_config_is_named(
    tmp_path: Path, setup: tuple[pd.DataFrame, RiskPredictor], edit: Any, needle: str
) -> None:
    _features, predictor = setup
    folder = predictor.save(tmp_path / "p")
    config_path = Path(folder) / "predictor.json"
    config = json.loads(config_path.read_text())
    edit(config)
    config_path.write_text(json.dumps(config))
    with pytest.raises(InputError, match=r"predictor\.json") as err:
        RiskPredictor.load(folder)
    assert needle in str(err.value)
    config_path.write_text("[1, 2]")
    with pytest.raises(InputError, match="not a PRLP risk predictor"):
        RiskPredictor.load(folder)


def test_save_load_round_trip_lstm(
    tmp_path: Path, setup: tuple[pd.DataFrame, RiskPredictor]
) -> None:
    from prlp.trajectory import fit_lstm

    features, predictor = setup
    lstm = fit_lstm(features, TrajectoryParams(epochs=1, hidden_size=8), seed=0)
    composed = RiskPredictor(lstm, predictor.phi_all)
    composed.save(tmp_path / "p")
    assert not any(p.suffix == ".pkl" for p in (tmp_path / "p").iterdir())
    loaded = RiskPredictor.load(tmp_path / "p")
    pd.testing.assert_frame_equal(loaded.predict(features), composed.predict(features))
    # the same folder re-saved with constant velocity: no stale LSTM is left to be registered
    from prlp.registry.model_files import ModelParts

    assert (
        ModelParts.from_predictor_dir(tmp_path / "p").trajectory == tmp_path / "p" / "trajectory.pt"
    )
    predictor.save(tmp_path / "p")
    assert not (tmp_path / "p" / "trajectory.pt").exists()
    assert ModelParts.from_predictor_dir(tmp_path / "p").trajectory is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]  # no temporary folder left
    other = tmp_path / "models"
    other.mkdir()
    (other / "clusters.json").write_text("{}")  # `-o models/kitti` by mistake
    with pytest.raises(InputError, match="is not a predictor folder"):
        predictor.save(other)
    assert [p.name for p in other.iterdir()] == ["clusters.json"]  # nothing deleted


def test_short_tracks_give_no_rows(setup: tuple[pd.DataFrame, RiskPredictor]) -> None:
    features, predictor = setup
    short = features.groupby("track_id").head(3)
    none = predictor.predict(short)
    assert len(none) == 0
    full = predictor.predict(features)
    assert list(none.columns[: len(full.columns)]) == list(full.columns)
    import pyarrow as pa

    types = [pa.Table.from_pandas(t, preserve_index=False).schema for t in (none, full)]
    for name in ("dataset", "track_id", "k", "level"):  # the risk schema's types, empty
        assert types[0].field(name).type == types[1].field(name).type, name


def test_history_lengths_other_than_the_networks_are_refused(
    setup: tuple[pd.DataFrame, RiskPredictor],
) -> None:
    from types import SimpleNamespace

    _, predictor = setup
    network = SimpleNamespace(max_obs=12, config={"min_obs": 4, "max_obs": 12}, t_pred=5, fps=6.5)
    RiskPredictor(network, predictor.phi_all, min_obs=4, max_obs=12)
    for lengths, named in (((2, 12), "min_obs 2"), ((4, 6), "max_obs 6")):
        with pytest.raises(InputError, match=f"{named} \\(the model was trained with"):
            RiskPredictor(network, predictor.phi_all, min_obs=lengths[0], max_obs=lengths[1])
    import copy

    other = copy.copy(predictor.phi_all)
    other.features = ("x", "y", "ttc")  # a classifier of other columns than the states
    with pytest.raises(InputError, match="classifier of x, y, ttc cannot classify"):
        RiskPredictor(network, other)


def test_a_missing_position_is_refused_not_served_as_the_rear_axle(
    setup: tuple[pd.DataFrame, RiskPredictor],
) -> None:
    features, predictor = setup
    track = features["track_id"].iloc[0]
    holed = features.copy()
    holed.loc[holed.index[holed["track_id"] == track][5], "x_c"] = np.nan
    with pytest.raises(InputError, match=rf"'x_c' is missing.*track '?{track}'?"):
        predictor.predict(holed)


@pytest.mark.shared_data
def test_real_kitti_levels(shared_data: Path) -> None:
    from conftest import shared_subdir

    from prlp.config import FeatureParams, ImportParams
    from prlp.datasets.kitti import load_kitti
    from prlp.features import compute_features

    tracks = load_kitti(shared_subdir(shared_data, "kitti-tracking"), ImportParams())
    features = compute_features(tracks, FeatureParams())
    found = discover_levels(features, FAST_CLUSTERING, seed=0)
    levels = found.labels["level"]
    assert set(levels) <= set(LEVELS)  # which levels exist is the naming rule's (test_risk_naming)
    states = features[list(STATE_COLUMNS)].to_numpy()
    phi = fit_classifier(states, levels.to_numpy(), "cubic", ClassifierParams(), 0, STATE_COLUMNS)
    assert np.mean(phi.predict(states) == levels.to_numpy()) > 0.95
    risk = RiskPredictor(ConstantVelocityPredictor(), phi).predict(features)
    assert len(risk) > 1000
    paper = RiskPredictor(ConstantVelocityPredictor(), phi, view="paper").predict(features)
    pd.testing.assert_frame_equal(
        risk[["track_id", "frame", "k"]], paper[["track_id", "frame", "k"]]
    )
    # causal inputs are noisier than whole-track LOWESS: the predicted paths differ
    assert not np.allclose(risk[["x", "y"]].to_numpy(), paper[["x", "y"]].to_numpy())
