"""Parity: the served pyfunc models, ``RiskPredictor`` and the evaluation predict the same.

All three build histories with :func:`prlp.history.build_histories`; these tests check the
outputs, not the wiring: the pyfunc models are saved with ``mlflow.pyfunc.save_model`` (the
bundle the platform serves, no tracking server) and loaded back with ``load_model``, and run on
tracks that have gaps, short pieces and both views' columns.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.config import ClassifierParams, TrajectoryParams
from prlp.predictor import STATE, RiskPredictor, predict_positions
from prlp.risk.synthetic import crossing_features
from prlp.risk.training import fit_classifier
from prlp.trajectory import ConstantVelocityPredictor


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def _levels(features: pd.DataFrame) -> np.ndarray:
    """Four levels by distance quartile (any labelling serves a parity check)."""
    dist = np.hypot(features["x"], features["y"]).to_numpy()
    edges = np.quantile(dist, [0.25, 0.5, 0.75])
    return np.asarray(LEVELS, dtype=object)[np.searchsorted(edges, dist)]


@pytest.fixture(scope="module")
def tracks() -> pd.DataFrame:
    """Synthetic tracks with a gap in some (two segments, one track id) and a too-short one."""
    features = crossing_features(24, frames=24, seed=5)
    gap = features["track_id"].isin(["s00001", "s00004"]) & features["frame"].between(9, 11)
    short = (features["track_id"] == "s00007") & (features["frame"] >= 3)
    return features[~gap & ~short].reset_index(drop=True)


@pytest.fixture(scope="module")
def predictor(tracks: pd.DataFrame) -> RiskPredictor:
    from prlp.trajectory import fit_lstm

    lstm = fit_lstm(tracks, TrajectoryParams(epochs=1, min_steps=0, hidden_size=8), seed=0)
    states = tracks[list(STATE)].to_numpy()
    phi = fit_classifier(
        states, _levels(tracks), "linear", ClassifierParams(), 0, STATE, platt=True
    )
    return RiskPredictor(lstm, phi, min_obs=4, max_obs=12)


def _served(model_dir: Path) -> object:
    import mlflow.pyfunc

    return mlflow.pyfunc.load_model(str(model_dir))


def test_served_risk_pyfunc_equals_risk_predictor(
    tmp_path: Path, tracks: pd.DataFrame, predictor: RiskPredictor
) -> None:
    from prlp.registry.model_files import ModelParts, save_risk_model

    parts = ModelParts(predictor=predictor.save(tmp_path / "predictor"))
    save_risk_model(parts, tmp_path / "risk-model")
    served = _served(tmp_path / "risk-model").predict(tracks)
    direct = predictor.predict(tracks)
    assert len(direct) > 0
    pd.testing.assert_frame_equal(served.reset_index(drop=True), direct)
    # gaps cut segments: no state of the gapped tracks is predicted from across the gap
    first = tracks.groupby("track_id")["frame"].min()
    assert not direct["track_id"].eq("s00007").any()  # 3 frames < min_obs
    for tid in ("s00001", "s00004"):
        frames = set(direct.loc[direct["track_id"] == tid, "frame"])
        assert frames.isdisjoint({first[tid] + f for f in (0, 1, 2)})
        assert frames.isdisjoint({12, 13, 14})  # after the gap: 3 frames of history only
        assert 15 in frames


@pytest.mark.parametrize("own_obs", [None, (6, 8)])
def test_served_trajectory_pyfunc_equals_risk_predictor_positions(
    tmp_path: Path, tracks: pd.DataFrame, predictor: RiskPredictor, own_obs: tuple | None
) -> None:
    """Both served models predict from the same states, also with the predictor's own
    min_obs/max_obs (recorded as the trajectory pyfunc's model config)."""
    from prlp.registry.model_files import save_trajectory_model
    from prlp.trajectory import save_model

    served_by = None
    if own_obs is not None:  # a network trained on other history lengths (6..8 rows)
        import copy

        trajectory = copy.copy(predictor.trajectory)
        trajectory.max_obs = own_obs[1]
        trajectory.config = {**trajectory.config, "min_obs": own_obs[0], "max_obs": own_obs[1]}
        predictor = RiskPredictor(
            trajectory, predictor.phi_all, min_obs=own_obs[0], max_obs=own_obs[1]
        )
        served_by = {"min_obs": own_obs[0], "max_obs": own_obs[1], "view": predictor.view}
    model_file = save_model(predictor.trajectory, tmp_path / "trajectory.pt")
    save_trajectory_model(Path(model_file), tmp_path / "trajectory-model", served_by)
    served = _served(tmp_path / "trajectory-model").predict(tracks)
    risk = predictor.predict(tracks)
    pd.testing.assert_frame_equal(
        served.reset_index(drop=True),
        risk[["track_id", "frame", "k", "x", "y"]].astype({"track_id": object}),
        check_dtype=False,
    )
    direct = predict_positions(
        predictor.trajectory, tracks, min_obs=predictor.min_obs, max_obs=predictor.max_obs
    )
    pd.testing.assert_frame_equal(served.reset_index(drop=True), direct, check_dtype=False)


def test_evaluation_predicts_what_the_predictor_predicts(tracks: pd.DataFrame) -> None:
    """The end-to-end evaluation's predicted paths equal ``RiskPredictor``'s on its test track.

    With the constant-velocity model the predicted paths depend only on the history rule (view,
    gaps, min_obs, max_obs), not on the per-fold fits, so the timeline the evaluation reports
    (runtime view) must match a predictor built outside it, row for row.
    """
    from prlp.config import load_params
    from prlp.risk.evaluation import evaluate_risk
    from prlp.risk.levels import discover_levels

    params = load_params(
        Path("no-such-params.yaml"),
        {
            "risk.repeats": 1,
            "risk.bootstrap": 10,
            "risk.clustering.k_min": 4,
            "risk.clustering.k_max": 4,
            "risk.clustering.method": "kpca_kmc",
            "risk.clustering.silhouette_sample": 500,
        },
        missing_ok=True,
    )
    definition = discover_levels(tracks, params.risk.clustering, seed=0).definition()
    _, timeline = evaluate_risk(
        tracks, definition, params, "linear", None, trajectory="cv", views=("runtime",)
    )
    assert len(timeline) > 0
    tp = params.trajectory
    states = tracks[list(STATE)].to_numpy()
    phi = fit_classifier(states, _levels(tracks), "linear", ClassifierParams(), 0, STATE)
    cv = ConstantVelocityPredictor(t_pred=tp.t_pred, fps=6.5)
    mine = RiskPredictor(cv, phi, min_obs=tp.min_obs, max_obs=tp.max_obs).predict(tracks)
    track = str(timeline["track_id"].iloc[0])
    mine = mine[mine["track_id"] == track]
    assert sorted(set(mine["frame"])) == sorted(timeline["frame"].tolist())
    for k in range(1, tp.t_pred + 1):
        at_k = mine[mine["k"] == k].set_index("frame").loc[timeline["frame"]]
        np.testing.assert_array_equal(at_k["x"].to_numpy(), timeline[f"pred_x_{k}"].to_numpy())
        np.testing.assert_array_equal(at_k["y"].to_numpy(), timeline[f"pred_y_{k}"].to_numpy())
