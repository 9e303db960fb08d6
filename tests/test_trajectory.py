"""LSTM predictor: interface, determinism, persistence, the study, the CLI, a real-data run.

Also: ``min_steps`` really sets the training length, minimum data sizes refuse with errors naming
the file, the study's protocol (scene folds × repeats, per-fold spread, runtime and paper views),
the served-model choice, ego-motion compensation, mirroring and held-out early stopping.
"""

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
from prlp.trajectory.study import choose_served, displacement_errors
from prlp.trajectory.training import (
    feature_windows,
    fit_windows,
    mirrored,
    training_epochs,
    validation_split,
)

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
    assert first == second  # a DVC metrics entry: identical run after run
    assert first["view"] == "runtime" and set(first["views"]) == {"paper"}
    assert set(first["ade"]) == {"lstm", "cv", "served"} and len(first["ade"]["lstm"]) == 2
    assert first["ade"]["served"] == first["ade"][first["served"]]
    assert first["t_pred"] == 5 and first["n_tracks"] == 24 and first["group_by"] == "scene"
    assert first["n_groups"] == 6 and first["repeats"] == TINY.repeats
    for m in ("lstm", "cv"):
        assert first["ade"][m][0] == pytest.approx(first["fde"][m][0])  # T=1: ADE = FDE
        assert first["ade"][m][1] <= first["fde"][m][1]
        for summary in first["per_fold"]["ade"][m]:
            assert len(summary["values"]) == TINY.folds * TINY.repeats
            assert summary["min"] <= summary["mean"] <= summary["max"]
    paper = first["views"]["paper"]
    assert paper["view"] == "paper" and "served" not in paper
    # the views differ in their inputs only: same windows, different histories
    assert paper["n_windows"] == first["n_windows"] and paper["ade"]["cv"] != first["ade"]["cv"]


def test_study_refuses_fewer_scenes_than_folds(tmp_path) -> None:
    few = synthetic_features(n_tracks=12, length=30, seed=1, scenes=2)
    with pytest.raises(InputError, match=r"f\.parquet: only 2 scene group"):
        evaluate_study(few, TINY, seed=0, dataset="x", source=tmp_path / "f.parquet")
    # grouping by track has enough groups
    tracks = TINY.model_copy(update={"group_by": "track", "repeats": 1})
    assert evaluate_study(few, tracks, seed=0, dataset="x", views=("runtime",))["n_groups"] == 12


def test_pooled_training_adds_windows_but_scores_the_same_windows(synthetic) -> None:
    other = synthetic_features(n_tracks=12, length=30, seed=5, noise=0.01)
    other["dataset"] = "other"
    other["track_id"] = "o-" + other["track_id"].astype(str)
    params = TINY.model_copy(update={"repeats": 1, "t_pred_study": [3]})
    alone = evaluate_study(synthetic, params, seed=0, dataset="s", views=("runtime",))
    pooled = evaluate_study(synthetic, params, 0, "s", views=("runtime",), pool=other)
    assert alone["pooled_windows"] == 0 and pooled["pooled_windows"] > 0
    assert pooled["n_windows"] == alone["n_windows"] and pooled["ade"]["cv"] == alone["ade"]["cv"]
    assert pooled["ade"]["lstm"] != alone["ade"]["lstm"]


def test_a_pool_holding_scored_scenes_is_refused(synthetic, tmp_path) -> None:
    """The pool joins every training fold: a scored scene in it would be trained on when tested."""
    params = TINY.model_copy(update={"repeats": 1, "t_pred_study": [3]})
    scene = str(synthetic["scene"].iloc[0])
    leaked = synthetic[synthetic["scene"] == scene].copy()
    with pytest.raises(InputError, match=rf"f\.parquet: --pool shares 1 scene\(s\) \(.*{scene}"):
        evaluate_study(synthetic, params, 0, "s", source=tmp_path / "f.parquet", pool=leaked)
    renamed = leaked.assign(scene="elsewhere")  # the same pedestrians under another scene name
    with pytest.raises(InputError, match=r"shares \d+ pedestrian\(s\)"):
        evaluate_study(synthetic, params, 0, "s", pool=renamed)


def _result(lstm: list[float], cv: list[float]) -> dict:
    from prlp.protocol import fold_summary

    def pooled(v: list[float]) -> float:
        return float(np.mean(v))

    return {
        "view": "runtime",
        "t_pred": 5,
        "t_pred_study": [5],
        "ade": {"lstm": [pooled(lstm)], "cv": [pooled(cv)]},
        "per_fold": {"ade": {"lstm": [fold_summary(lstm)], "cv": [fold_summary(cv)]}},
    }


def test_served_model_is_never_worse_than_constant_velocity() -> None:
    assert choose_served(_result([0.8, 0.9], [1.0, 1.0]))[0] == "lstm"
    served, selection = choose_served(_result([1.1, 0.9], [1.0, 1.0]))
    assert served == "cv" and selection["fold_wins"] == 0.5  # a tie on average is not a win
    assert choose_served(_result([1.2, 0.9], [1.0, 1.0]))[0] == "cv"
    # lower pooled and mean ADE, won on the fold with large errors only: not served
    served, selection = choose_served(_result([1.6, 0.46, 0.46], [2.0, 0.4, 0.4]))
    assert selection["fold_mean_ade"]["lstm"] < selection["fold_mean_ade"]["cv"]
    assert selection["fold_ratio_mean"] > 1 and served == "cv"
    out = choose_served(_result([0.5], [1.0]) | {"t_pred": 3})
    assert out[0] == "cv" and "reason" in out[1]


def test_min_steps_sets_the_training_length(synthetic: pd.DataFrame) -> None:
    windows, fps, cols = feature_windows(synthetic, TINY, 3)
    batches = -(-len(windows) // TINY.batch_size)
    by_steps = TINY.model_copy(update={"epochs": 1, "min_steps": 3 * batches})
    by_epochs = TINY.model_copy(update={"epochs": 3, "min_steps": 0})
    assert training_epochs(len(windows), by_steps) == 3
    one = TINY.model_copy(update={"epochs": 1, "min_steps": 0})
    h = windows.history[:20], windows.lengths[:20]
    a = fit_windows(windows, by_steps, 0, fps=fps, columns=cols).predict_padded(*h)
    b = fit_windows(windows, by_epochs, 0, fps=fps, columns=cols).predict_padded(*h)
    c = fit_windows(windows, one, 0, fps=fps, columns=cols).predict_padded(*h)
    assert np.array_equal(a, b)  # 1 epoch raised to 3 by min_steps = 3 epochs
    assert not np.array_equal(a, c)


def test_training_refuses_too_little_data(synthetic: pd.DataFrame, tmp_path) -> None:
    source = tmp_path / "tiny.parquet"
    two = synthetic[synthetic["track_id"].isin(["p0", "p1"])]
    with pytest.raises(InputError, match=r"tiny\.parquet: only 2 track\(s\).*trajectory\.folds"):
        fit_lstm(two, TINY, seed=0, source=source)
    few = TINY.model_copy(update={"folds": 2, "min_windows": 10_000})
    with pytest.raises(InputError, match=r"tiny\.parquet: only \d+ window\(s\).*min_windows"):
        fit_lstm(synthetic, few, seed=0, source=source)
    short = synthetic[synthetic["frame"] < 5]
    with pytest.raises(InputError, match=r"tiny\.parquet: no track is long enough"):
        fit_lstm(short, TINY, seed=0, t_pred=4, source=source)


def test_mirroring_and_validation_split(synthetic: pd.DataFrame) -> None:
    params = TINY.model_copy(update={"extra_inputs": True})
    windows, _, cols = feature_windows(synthetic, params, 3)
    both = mirrored(windows, cols)
    n = len(windows)
    assert len(both) == 2 * n
    np.testing.assert_array_equal(both.history[n:, :, 1], -windows.history[:, :, 1])
    np.testing.assert_array_equal(both.history[n:, :, 0], windows.history[:, :, 0])
    np.testing.assert_array_equal(both.history[n:, :, 3], -windows.history[:, :, 3])  # yaw rate
    np.testing.assert_array_equal(both.history[n:, :, 2], windows.history[:, :, 2])  # speed
    np.testing.assert_array_equal(both.future[n:, :, 1], -windows.future[:, :, 1])
    fit, held = validation_split(windows.groups, 0.34, seed=0)
    assert held is not None and len(fit) + len(held) == n
    held_groups = set(windows.groups[held])
    assert len(held_groups) == 2 and not held_groups & set(windows.groups[fit])
    assert validation_split(windows.groups, 0.0, seed=0)[1] is None
    assert validation_split(np.array(["a"] * 5), 0.5, seed=0)[1] is None


def test_held_out_early_stopping_keeps_the_baseline_on_noise() -> None:
    """On futures that are pure noise around constant velocity, nothing generalises: the member
    keeps its untrained weights, i.e. constant velocity plus the mean training residual."""
    from prlp.trajectory.windows import Windows

    rng = np.random.default_rng(0)
    n, length = 600, 8
    step = rng.normal(0, 0.3, (n, 1, 2))
    history = np.cumsum(np.repeat(step, length, axis=1), axis=1)
    cv = history[:, -1:, :] + np.arange(1, 4)[None, :, None] * step
    future = cv + rng.normal(0, 0.5, (n, 3, 2))
    groups = np.array([f"s{i % 10}" for i in range(n)], dtype=object)
    windows = Windows(history, np.full(n, length), future, groups)
    params = TINY.model_copy(update={"epochs": 5, "validation_share": 0.3, "max_obs": length})
    model = fit_windows(windows, params, 0, fps=6.5, columns=("x", "y"))
    offset = model.predict_padded(history, windows.lengths) - cv
    np.testing.assert_allclose(offset, np.broadcast_to(offset[0], offset.shape), atol=1e-6)
    free = fit_windows(windows, params.model_copy(update={"validation_share": 0.0}), 0,
                       fps=6.5, columns=("x", "y"))  # fmt: skip
    moved = free.predict_padded(history, windows.lengths) - cv
    assert np.ptp(moved, axis=0).max() > 1e-3  # without it, training does move the output


def test_ego_frame_predicts_a_static_pedestrian_exactly() -> None:
    """A pedestrian standing still while the vehicle drives a constant curve: in the vehicle
    frame it swings round (constant velocity errs); in the ego-compensated frame it is static."""
    from prlp.trajectory.ego import from_pose_frame
    from prlp.trajectory.lstm import LSTMPredictor, TrajectoryNet

    dt, v, w, n = 1 / 6.5, 6.0, 0.4, 14
    heading = np.arange(n) * w * dt
    mid = heading[:-1] + 0.5 * w * dt
    poses = np.stack(
        [
            np.r_[0, np.cumsum(v * dt * np.cos(mid))],
            np.r_[0, np.cumsum(v * dt * np.sin(mid))],
            heading,
        ],
        axis=-1,
    )
    rel = from_pose_frame(np.broadcast_to([25.0, 4.0], (n, 2)), poses)
    rows = np.column_stack([rel, np.full(n, v), np.full(n, w)])
    cols = ("x", "y", "ego_speed", "ego_yaw_rate")
    net = TrajectoryNet(7, 4, 1, 5)  # zero head: the untrained network is the reference
    model = LSTMPredictor([net], t_pred=5, input_columns=cols, fps=6.5, max_obs=9,
                          target="residual_cv", frame="ego")  # fmt: skip
    pred = model.predict([rows[:9]])[0]
    np.testing.assert_allclose(pred, rel[9:14], atol=1e-9)
    cv = ConstantVelocityPredictor(5, 6.5, cols).predict([rows[:9]])[0]
    assert np.abs(cv - rel[9:14]).max() > 0.05
    with pytest.raises(ValueError, match="ego"):
        LSTMPredictor([net], t_pred=5, input_columns=("x", "y"), fps=6.5, max_obs=9,
                      target="residual_cv", frame="ego")  # fmt: skip


def test_ego_frame_model_trains_saves_and_loads(synthetic: pd.DataFrame, tmp_path) -> None:
    params = TINY.model_copy(update={"frame": "ego", "mirror": True, "ensemble": 2})
    model = fit_lstm(synthetic, params, seed=0, t_pred=3)
    assert model.frame == "ego" and len(model.nets_) == 2
    assert model.input_columns == ("x", "y", "ego_speed", "ego_yaw_rate")
    loaded = load_model(save_model(model, tmp_path / "ego.pt"))
    h = [synthetic[list(model.input_columns)].to_numpy()[:10]]
    assert loaded.frame == "ego" and np.array_equal(loaded.predict(h), model.predict(h))


def test_served_constant_velocity_artifact_roundtrip(tmp_path) -> None:
    cv = ConstantVelocityPredictor(4, 6.5)
    path = save_model(cv, tmp_path / "cv.pt", {"served": "cv", "ratio": 1.3})
    payload = torch.load(path, weights_only=True)
    assert payload["config"]["served"] == "cv" and payload["state_dicts"] == []
    loaded = load_model(path)
    assert isinstance(loaded, ConstantVelocityPredictor) and loaded.t_pred == 4
    assert loaded.audit == {"served": "cv", "ratio": 1.3}
    again = save_model(loaded, tmp_path / "again.pt")  # the audit travels with the model
    assert again.read_bytes() == path.read_bytes()


def test_per_horizon_study_trains_one_model_per_horizon(synthetic: pd.DataFrame) -> None:
    params = TINY.model_copy(update={"study_mode": "per_horizon", "epochs": 1})
    result = evaluate_study(synthetic, params, seed=3, dataset="synthetic")
    assert result["study_mode"] == "per_horizon" and len(result["ade"]["cv"]) == 2


def test_the_served_choice_audits_a_network_trained_as_the_served_one(synthetic) -> None:
    """slice mode scores a t_pred network at t_pred (the served kind), the cut T_max one elsewhere.

    With the same folds and seeds, its ADE at t_pred is the per-horizon study's; at the other
    horizons below T_max the cut network is scored, which the per-horizon study does not.
    """
    base = TINY.model_copy(
        update={"epochs": 1, "repeats": 1, "t_pred_study": [1, 2, 3], "t_pred": 2}
    )
    sliced = evaluate_study(synthetic, base, seed=3, dataset="s", views=("runtime",))
    each = evaluate_study(
        synthetic, base.model_copy(update={"study_mode": "per_horizon"}), 3, "s", views=("runtime",)
    )
    assert sliced["ade"]["lstm"][1] == each["ade"]["lstm"][1]  # t_pred = 2: the same network
    assert sliced["ade"]["lstm"][2] == each["ade"]["lstm"][2]  # T_max: trained at T_max in both
    assert sliced["ade"]["lstm"][0] != each["ade"]["lstm"][0]  # T = 1: the cut T_max network
    assert sliced["selection"]["ade"]["lstm"] == each["ade"]["lstm"][1]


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
        "  t_pred_study: [1, 2, 3]\n  repeats: 1\n"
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
    speed_file = tmp_path / "metrics" / "speed" / "synthetic.json"
    out = runner.invoke(
        app,
        [*args, "--plots-dir", str(tmp_path / "plots"), "--params", str(params),
         "--speed", str(speed_file)],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    data = json.loads(metrics.read_text())
    assert set(data) == {"other", "synthetic"}
    assert len(data["synthetic"]["ade"]["lstm"]) == 3 and data["synthetic"]["t_pred"] == 3
    csv = pd.read_csv(tmp_path / "plots" / "trajectory_synthetic.csv")
    assert list(csv.columns) == ["t_pred", "ade_lstm", "ade_cv", "fde_lstm", "fde_cv"]
    assert csv["t_pred"].tolist() == [1, 2, 3]
    assert csv["ade_cv"].tolist() == pytest.approx(data["synthetic"]["ade"]["cv"], abs=1e-6)
    assert (tmp_path / "plots" / "trajectory_synthetic.png").stat().st_size > 1000
    entry = data["synthetic"]
    assert entry["served"] in ("lstm", "cv") and "paper" in entry["views"]
    assert entry["selection"]["t_pred"] == 3
    speed = json.loads((tmp_path / "metrics" / "speed" / "synthetic.json").read_text())
    assert speed["trajectory"]["study_cpu_s"] > 0  # timings stay out of the DVC metrics
    # train serves what the study chose; a study saying "cv" gives a constant-velocity file
    served = tmp_path / "served.pt"
    args = ["trajectory", "train", str(feats), "-o", str(served), "--params", str(params)]
    out = runner.invoke(app, [*args, "--study", str(metrics), "--dataset", "synthetic"])
    assert out.exit_code == 0, out.output
    model = load_model(served)
    assert type(model).__name__ == ("LSTMPredictor" if entry["served"] == "lstm" else
                                    "ConstantVelocityPredictor")  # fmt: skip
    assert model.audit["served"] == entry["served"]
    data["synthetic"]["served"] = "cv"
    metrics.write_text(json.dumps(data))
    out = runner.invoke(app, [*args, "--study", str(metrics), "--dataset", "synthetic"])
    assert out.exit_code == 0, out.output
    assert isinstance(load_model(served), ConstantVelocityPredictor)
    out = runner.invoke(app, [*args, "--study", str(metrics)])  # two datasets: which one?
    assert out.exit_code != 0 and "pass --dataset" in str(out.exception)
    out = runner.invoke(app, ["trajectory", "train", str(tmp_path / "missing.parquet")])
    assert out.exit_code != 0
    bad = [*args[:2], str(feats), "--dataset", "../../x", "--params", str(params)]
    out = runner.invoke(app, ["trajectory", "evaluate", *bad[2:]])
    assert out.exit_code != 0


def test_cli_train_refuses_one_track_naming_the_file(synthetic: pd.DataFrame, tmp_path) -> None:
    from prlp.cli import app
    from prlp.io import write_parquet
    from prlp.schema import validate

    one = synthetic[synthetic["track_id"] == "p0"]
    feats = write_parquet(validate(one, "features"), tmp_path / "one.parquet")
    out = CliRunner().invoke(app, ["trajectory", "train", str(feats), "-o", str(tmp_path / "m.pt")])
    assert out.exit_code != 0
    message = str(out.exception)  # prlp.cli.main prints it as one line
    assert "one.parquet" in message and "track" in message and "\n" not in message
    assert not (tmp_path / "m.pt").exists()
