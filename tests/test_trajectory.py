"""LSTM predictor: interface, determinism, persistence, the study, the CLI, a real-data run."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from trajectory_fixtures import synthetic_features
from typer.testing import CliRunner

from prlp.config import TrajectoryParams
from prlp.errors import InputError
from prlp.trajectory import (
    ConstantVelocityPredictor,
    LSTMPredictor,
    evaluate_study,
    fit_lstm,
    load_model,
    save_model,
)
from prlp.trajectory.study import displacement_errors
from prlp.trajectory.training import feature_windows

TINY = TrajectoryParams(
    hidden_size=16, epochs=3, min_steps=0, batch_size=64, t_pred_study=[1, 3], folds=3, max_obs=8
)


@pytest.fixture(scope="module")
def synthetic() -> pd.DataFrame:
    return synthetic_features(n_tracks=24, length=30, seed=0, noise=0.01)


@pytest.fixture(scope="module")
def model(synthetic: pd.DataFrame) -> LSTMPredictor:
    return fit_lstm(synthetic, TINY, seed=7, t_pred=4)


def test_predictor_interface_and_shapes(model: LSTMPredictor) -> None:
    assert model.t_pred == 4 and model.input_columns == ("x", "y") and model.fps == 6.5
    rng = np.random.default_rng(0)
    histories = [rng.normal(size=(n, 2)) for n in (2, 5, 8, 20)]  # shorter and longer than max_obs
    out = model.predict(histories)
    assert out.shape == (4, 4, 2) and out.dtype == np.float64 and np.isfinite(out).all()
    assert model.predict([]).shape == (0, 4, 2)
    # only the last max_obs rows matter
    long = rng.normal(size=(20, 2))
    np.testing.assert_array_equal(model.predict([long]), model.predict([long[-8:]]))
    # a batch predicts each history as if alone
    np.testing.assert_allclose(model.predict(histories)[1], model.predict([histories[1]])[0])
    with pytest.raises(ValueError, match="need"):
        model.predict([np.zeros((3, 4))])


def test_extra_inputs_widen_the_history_rows(synthetic: pd.DataFrame) -> None:
    params = TINY.model_copy(update={"extra_inputs": True, "epochs": 1})
    extra = fit_lstm(synthetic, params, seed=0, t_pred=2)
    assert extra.input_columns == ("x", "y", "ego_speed", "ego_yaw_rate")
    assert extra.predict([np.ones((5, 4))]).shape == (1, 2, 2)


def test_same_seed_same_model_bit_for_bit(synthetic: pd.DataFrame, model: LSTMPredictor) -> None:
    again = fit_lstm(synthetic, TINY, seed=7, t_pred=4)
    other = fit_lstm(synthetic, TINY, seed=8, t_pred=4)
    h = [synthetic[["x", "y"]].to_numpy()[:10]]
    assert np.array_equal(model.predict(h), again.predict(h))
    assert not np.array_equal(model.predict(h), other.predict(h))


def test_save_load_roundtrip_with_weights_only(model: LSTMPredictor, tmp_path) -> None:
    path = save_model(model, tmp_path / "m" / "traj.pt")
    payload = torch.load(path, weights_only=True)
    assert payload["config"]["t_pred"] == 4
    recorded = payload["config"]["params"]
    assert recorded["hidden_size"] == 16 and "folds" not in recorded  # only what training reads
    assert json.loads((tmp_path / "m" / "traj.pt.json").read_text())["target"] == model.target
    twin = save_model(model, tmp_path / "other.pt")
    assert twin.read_bytes() == path.read_bytes()  # byte-deterministic (DVC hashes outputs)
    loaded = load_model(path)
    h = [np.cumsum(np.ones((6, 2)), axis=0)]
    assert np.array_equal(loaded.predict(h), model.predict(h))
    assert (loaded.t_pred, loaded.input_columns, loaded.fps) == (4, ("x", "y"), 6.5)
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    with pytest.raises(InputError, match=r"bad\.pt"):
        load_model(tmp_path / "bad.pt")


def test_study_is_deterministic_and_shaped(synthetic: pd.DataFrame) -> None:
    first = evaluate_study(synthetic, TINY, seed=3, dataset="synthetic")
    second = evaluate_study(synthetic, TINY, seed=3, dataset="synthetic")
    assert first["ade"] == second["ade"] and first["fde"] == second["fde"]
    assert set(first["ade"]) == {"lstm", "cv"} and len(first["ade"]["lstm"]) == 2
    assert first["t_pred"] == 5 and first["n_tracks"] == 24
    for m in ("lstm", "cv"):
        assert first["ade"][m][0] == pytest.approx(first["fde"][m][0])  # T=1: ADE = FDE
        assert first["ade"][m][1] <= first["fde"][m][1]


def test_per_horizon_study_trains_one_model_per_horizon(synthetic: pd.DataFrame) -> None:
    params = TINY.model_copy(update={"study_mode": "per_horizon", "epochs": 1})
    result = evaluate_study(synthetic, params, seed=3, dataset="synthetic")
    assert result["study_mode"] == "per_horizon" and len(result["ade"]["cv"]) == 2


def _zero_motion_ade(windows) -> float:
    last = windows.history[:, -1:, :2]
    return float(
        displacement_errors(np.broadcast_to(last, windows.future.shape), windows.future)[0].mean()
    )


@pytest.mark.shared_data
def test_tiny_real_run_beats_zero_motion(shared_data) -> None:
    from conftest import shared_subdir

    from prlp.config import load_params
    from prlp.datasets.vci import load_vci
    from prlp.features import compute_features

    root = shared_subdir(shared_data, "vci-dut") / "trajectories_filtered"
    params = load_params()
    clips = [root / f"intersection_0{i}_traj_ped_filtered.csv" for i in range(1, 5)]
    tracks = pd.concat([load_vci(c, params.import_, dataset="vci-dut") for c in clips])
    features = compute_features(tracks, params.features)
    tracks_ids = np.array(sorted(features["track_id"].unique()))
    test_ids = set(tracks_ids[::4])
    train = features[~features["track_id"].isin(test_ids)]
    test = features[features["track_id"].isin(test_ids)]
    tp = TrajectoryParams(hidden_size=32, epochs=4, min_steps=0, batch_size=64)
    model = fit_lstm(train, tp, seed=0, t_pred=5)
    windows, _, _ = feature_windows(test, tp, 5)
    ade = displacement_errors(
        model.predict_padded(windows.history, windows.lengths), windows.future
    )[0]
    cv = ConstantVelocityPredictor(5).predict(windows.histories())
    assert ade.mean() < 0.2 * _zero_motion_ade(windows)  # measured: 0.041 vs 0.79 m
    assert ade.mean() < 1.5 * displacement_errors(cv, windows.future)[0].mean()


def test_cli_train_and_evaluate(synthetic: pd.DataFrame, tmp_path) -> None:
    from prlp.cli import app
    from prlp.io import write_parquet
    from prlp.schema import validate

    feats = write_parquet(validate(synthetic, "features"), tmp_path / "f.parquet")
    params = tmp_path / "params.yaml"
    params.write_text(
        "trajectory:\n  hidden_size: 8\n  epochs: 1\n  min_steps: 0\n  t_pred: 3\n  folds: 3\n"
        "  t_pred_study: [1, 2, 3]\n"
    )
    runner = CliRunner()
    out = runner.invoke(
        app,
        ["trajectory", "train", str(feats), "-o", str(tmp_path / "m.pt"), "--params", str(params)],
    )
    assert out.exit_code == 0, out.output
    assert load_model(tmp_path / "m.pt").t_pred == 3
    metrics = tmp_path / "metrics" / "trajectory.json"
    metrics.parent.mkdir()
    metrics.write_text(json.dumps({"other": {"t_pred": 5}}))
    args = ["trajectory", "evaluate", str(feats), "--dataset", "synthetic", "-o", str(metrics)]
    out = runner.invoke(
        app, [*args, "--plots-dir", str(tmp_path / "plots"), "--params", str(params)]
    )
    assert out.exit_code == 0, out.output
    data = json.loads(metrics.read_text())
    assert set(data) == {"other", "synthetic"}
    assert len(data["synthetic"]["ade"]["lstm"]) == 3 and data["synthetic"]["t_pred"] == 3
    csv = pd.read_csv(tmp_path / "plots" / "trajectory_synthetic.csv")
    assert list(csv.columns) == ["t_pred", "ade_lstm", "ade_cv", "fde_lstm", "fde_cv"]
    assert csv["t_pred"].tolist() == [1, 2, 3]
    assert csv["ade_cv"].tolist() == pytest.approx(data["synthetic"]["ade"]["cv"], abs=1e-6)
    assert (tmp_path / "plots" / "trajectory_synthetic.png").stat().st_size > 1000
    out = runner.invoke(app, ["trajectory", "train", str(tmp_path / "missing.parquet")])
    assert out.exit_code != 0
