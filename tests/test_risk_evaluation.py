"""End-to-end risk evaluation: reviewer metrics, lead time, bootstrap intervals, the protocol."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd
import pytest
from risk_fixtures import small_risk_params
from threadpoolctl import threadpool_limits

from prlp.config import Params
from prlp.errors import InputError
from prlp.risk.evaluation import evaluate_risk
from prlp.risk.levels import discover_levels
from prlp.risk.scores import bootstrap_difference, bootstrap_rates, lead_times, score
from prlp.risk.synthetic import crossing_features

D, A, J, IS = "Dangerous", "Alert", "Jointly Safe", "Independently Safe"


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def test_score_balanced_accuracy_macro_f1_and_transitions() -> None:
    true = np.array([D, D, D, D, J, J, J, J, J, J, J, J])
    pred = np.array([D, D, J, J, J, J, J, J, J, J, J, J])
    current = np.array([J, D, J, D, J, J, J, J, J, J, J, J])
    s = score(true, pred, current)
    assert s["accuracy"] == pytest.approx(10 / 12)
    # recall D = 0.5, J = 1.0
    assert s["balanced_accuracy"] == pytest.approx(0.75)
    # F1 D = 2*2/(4+2) = 2/3; F1 J = 2*8/(8+10) = 8/9
    assert s["macro_f1"] == pytest.approx((2 / 3 + 8 / 9) / 2)
    assert s["error"] == {"Jointly Safe": 0.0, "Dangerous": 0.5}
    # transitions into Dangerous: rows 0 and 2 (current J, true D): one hit
    assert s["transition_recall"] == {"Dangerous": 0.5, "Alert": None}
    assert s["n_change"] == 2 and s["change_accuracy"] == 0.5


def test_false_and_missed_warnings_count_warnings_not_levels() -> None:
    a, i = "Alert", "Independently Safe"
    true = np.array([D, D, a, a, J, J, i, i])
    # A true Alert called Dangerous is an Alert miss but still a warning; a true Dangerous
    # called Jointly Safe is a missed warning; one of four safe states is called Alert.
    pred = np.array([D, J, D, a, J, a, i, i])
    s = score(true, pred, true)
    assert s["error"]["Alert"] == 0.5 and s["error"]["Dangerous"] == 0.5
    assert s["missed_warning"] == pytest.approx(1 / 4)
    assert s["false_warning"] == pytest.approx(1 / 4)
    assert s["dangerous_precision"] == pytest.approx(1 / 2)
    assert score(true[4:], pred[4:], true[4:])["missed_warning"] is None  # no risky state


def test_lead_time_of_a_dangerous_onset() -> None:
    # one segment of 8 rows; the true level turns Dangerous at row 5
    rows = np.array([J, J, J, J, J, D, D, J])
    origin = np.arange(3, 8)  # observed states from row 3
    t_pred = 3
    target = origin[:, None] + np.arange(1, t_pred + 1)[None, :]
    target = np.where(target < 8, target, -1)
    predicted = np.full(target.shape, J, dtype=object)
    assert lead_times(origin, target, rows, predicted).tolist() == [0]  # never warned
    # the prediction made at row 3 says Dangerous for row 5 (horizon 2): 2 frames of warning
    predicted[0, 1] = D
    assert lead_times(origin, target, rows, predicted).tolist() == [2]
    # a later prediction (row 4, horizon 1) does not shorten the first warning
    predicted[1, 0] = D
    assert lead_times(origin, target, rows, predicted).tolist() == [2]


def test_bootstrap_interval_brackets_the_rate_and_narrows_with_scenes() -> None:
    rng = np.random.default_rng(0)
    total = rng.integers(20, 40, 10).astype(float)
    correct = np.round(total * 0.7)
    value, (lo, hi) = bootstrap_rates(correct, total, 500, 0)
    assert lo <= value <= hi
    many_total = np.tile(total, 10)
    _, (lo2, hi2) = bootstrap_rates(np.tile(correct, 10) + 0, many_total, 500, 0)
    assert hi2 - lo2 <= hi - lo + 1e-12
    diff, (dlo, dhi) = bootstrap_difference(correct, correct * 0.5, total, 500, 0)
    assert dlo <= diff <= dhi and diff > 0
    assert bootstrap_rates(np.zeros(3), np.zeros(3), 100, 0) == (None, [None, None])


@pytest.fixture(scope="module")
def evaluated() -> tuple[dict, Params]:
    features = crossing_features(70, frames=18, seed=11)
    params = small_risk_params(repeats=2, bootstrap=50)
    found = discover_levels(features, params.risk.clustering, 0)
    definition = found.definition("synthetic")
    metrics, _timeline = evaluate_risk(features, definition, params, "linear", "linear", "cv")
    return metrics, params


def test_evaluation_reports_views_baselines_and_protocol(evaluated: tuple[dict, Params]) -> None:
    metrics, _params = evaluated
    # DESIGN.md contract keys at the top level (the runtime view)
    for key in ("accuracy", "labels", "confusion", "error"):
        assert key in metrics
    assert metrics["view"] == "runtime"
    paper = metrics["views"]["paper"]
    assert set(paper["baselines"]) == {"cv", "persistence"}
    assert metrics["protocol"]["group_by"] == "scene"
    assert metrics["protocol"]["groups"] == 7  # crossing_features: 7 scenes
    # every fold of every repeat has its value
    assert len(metrics["folds"]["model"]["accuracy"]["values"]) == 3 * 2
    for name in ("model", "cv", "persistence"):
        per_k = metrics["change_accuracy_per_horizon"][name]
        assert set(per_k) == {str(k) for k in range(1, 6)}
        for entry in per_k.values():
            if entry["value"] is not None:
                assert entry["ci"][0] <= entry["value"] + 1e-12
                assert entry["value"] <= entry["ci"][1] + 1e-12
    assert metrics["lead_time"]["model"]["n_onsets"] >= 0
    # per-horizon miss rates pool back to the overall one (support-weighted)
    confusion = np.asarray(metrics["confusion"])
    for level in ("Dangerous", "Alert"):
        i = metrics["labels"].index(level)
        per_k = metrics["error_per_horizon"]["model"]
        assert set(per_k) == {str(k) for k in range(1, 6)}
        rates = [v[level] for v in per_k.values() if level in v]
        if confusion[i].sum():
            assert min(rates) - 1e-12 <= metrics["error"][level] <= max(rates) + 1e-12
    # how much of the test data the fold's level definition had to extrapolate to
    assert 0 <= metrics["protocol"]["far_test_share"] <= 1
    # the current observed state classified with no prediction (horizon 0)
    now = metrics["now"]
    assert 0 <= now["accuracy"] <= 1 and now["n"] > 0
    assert set(now["error"]) <= set(metrics["labels"])
    assert 0 <= metrics["balanced_accuracy"] <= 1 and 0 <= metrics["macro_f1"] <= 1
    # the TTC-only classifier is scored against its own TTC clustering
    assert metrics["ttc_only"]["truth"].startswith("its own")
    # with a constant-velocity "model", the model and the cv baseline coincide
    assert metrics["accuracy"] == pytest.approx(metrics["baselines"]["cv"]["accuracy"])


def test_fewer_scenes_than_folds_is_refused() -> None:
    features = crossing_features(20, frames=12, seed=2).assign(scene="one")
    params = Params(risk={"folds": 3, "repeats": 1})
    definition = {"k": 4, "method": "kpca_kmc", "centroids": np.zeros((4, 5)).tolist(),
                  "names": [D, A, J, IS]}  # fmt: skip
    with pytest.raises(InputError, match=r"f\.parquet: only 1 scene\(s\) for 3 folds"):
        evaluate_risk(features, definition, params, "linear", None, "cv", source="f.parquet")


def test_evaluation_figures_include_change_accuracy(
    evaluated: tuple[dict, Params], tmp_path
) -> None:
    import pandas as pd

    from prlp.report.risk_plots import evaluation_figures

    metrics, _ = evaluated
    written = evaluation_figures(metrics, pd.DataFrame(), tmp_path)
    assert {p.name for p in written} == {"confusion.png", "change_accuracy.png"}
    table = pd.read_csv(tmp_path / "change_accuracy.csv")
    assert set(table["view"]) == {"runtime", "paper"}
    assert set(table["predictor"]) == {"model", "cv", "persistence"}


def test_cli_evaluates_the_served_trajectory_model(tmp_path) -> None:
    import json

    from typer.testing import CliRunner

    from prlp.cli import app
    from prlp.io import file_md5

    feats = tmp_path / "features.parquet"
    crossing_features(40, frames=16, seed=5).to_parquet(feats)
    params = tmp_path / "params.yaml"
    params.write_text(
        "risk:\n  folds: 3\n  repeats: 1\n  bootstrap: 20\n"
        "  clustering: {k_min: 4, k_max: 4, method: kpca_kmc, stability_resamples: 0}\n"
        "  classifier: {folds: 3, kernels: [linear]}\n"
        "trajectory: {hidden_size: 8, epochs: 1, min_steps: 0, folds: 3, repeats: 1}\n"
    )
    runner = CliRunner()
    common = ["--params", str(params)]
    clusters, classifiers = tmp_path / "clusters.json", tmp_path / "classifier"
    done = runner.invoke(app, ["risk", "cluster", str(feats), "-o", str(clusters), *common])
    assert done.exit_code == 0, done.output
    train = ["risk", "train", str(feats), "--clusters", str(clusters), "-o", str(classifiers)]
    # clusters.json names its labels file by md5: a pair split by a crash between the two
    # renames (or a swapped labels file) is refused, not trained on
    labels = tmp_path / "clusters.labels.parquet"
    assert json.loads(clusters.read_text())["labels_md5"] == file_md5(labels)
    written = labels.read_bytes()
    pd.read_parquet(labels).iloc[::-1].to_parquet(labels)
    done = runner.invoke(app, [*train, *common])
    assert isinstance(done.exception, InputError) and "not the labels file" in str(done.exception)
    assert not classifiers.exists()
    labels.write_bytes(written)
    done = runner.invoke(app, [*train, *common])
    assert done.exit_code == 0, done.output
    evaluate = ["risk", "evaluate", str(feats), "--clusters", str(clusters),
                "--classifiers", str(classifiers), *common]  # fmt: skip
    # the default (risk.trajectory: served) needs the study that chose the served model
    done = runner.invoke(app, evaluate)
    assert isinstance(done.exception, InputError) and "pass --study" in str(done.exception)
    study = tmp_path / "trajectory.json"
    study.write_text(json.dumps({"synthetic": {"t_pred": 5, "served": "cv"}}))
    metrics = tmp_path / "risk.json"
    done = runner.invoke(app, [*evaluate, "--study", str(study), "--metrics", str(metrics)])
    assert done.exit_code == 0, done.output
    entry = json.loads(metrics.read_text())["synthetic"]
    assert entry["trajectory"] == "cv"  # what is served is what the gate's numbers describe
    assert entry["accuracy"] == entry["baselines"]["cv"]["accuracy"]
