"""The warning operating point of Φ_all: chosen on training predictions, saved and served."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from risk_fixtures import small_risk_params
from threadpoolctl import threadpool_limits

from prlp import LEVELS
from prlp.config import Params
from prlp.risk.classifier import LevelClassifier
from prlp.risk.evaluation import evaluate_risk
from prlp.risk.fast_svm import vote
from prlp.risk.levels import discover_levels
from prlp.risk.operating_point import (
    BIASES,
    OperatingPoint,
    calibrate,
    choose_operating_point,
    pair_offsets,
)
from prlp.risk.synthetic import crossing_features
from prlp.risk.training import fit_classifier

CLASSES = np.array(sorted(LEVELS))  # the classifier's (alphabetical) class order


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


def _noisy_decisions(seed: int, n: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """One-vs-one values of a classifier that confuses Dangerous with the safe levels."""
    rng = np.random.default_rng(seed)
    true = rng.choice(CLASSES, size=n, p=[0.15, 0.2, 0.35, 0.3])
    score = rng.normal(0, 1.0, size=(n, len(CLASSES)))
    score[np.arange(n), np.searchsorted(CLASSES, true)] += 3.0
    score[:, list(CLASSES).index("Dangerous")] -= 1.5  # the plain vote under-calls Dangerous
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    decision = np.stack([score[:, i] - score[:, j] for i, j in pairs], axis=1)
    return decision, true


def _miss(true: np.ndarray, pred: np.ndarray, level: str) -> float:
    return float(np.mean(pred[true == level] != level))


def test_offsets_favour_the_risky_levels_pair_by_pair() -> None:
    offsets = pair_offsets(CLASSES, dangerous_bias=2.0, risky_bias=1.0)
    pairs = [(CLASSES[i], CLASSES[j]) for i in range(4) for j in range(i + 1, 4)]
    got = dict(zip(pairs, offsets, strict=True))
    assert got[("Alert", "Dangerous")] == -2.0  # towards Dangerous, the pair's second class
    assert got[("Alert", "Independently Safe")] == 1.0  # risky over safe
    assert got[("Dangerous", "Jointly Safe")] == 3.0  # both
    assert got[("Independently Safe", "Jointly Safe")] == 0.0  # two safe levels: untouched
    # a large Dangerous offset makes every vote Dangerous
    decision, _ = _noisy_decisions(0, 200)
    big = CLASSES[vote(decision + pair_offsets(CLASSES, 100.0, 0.0), 4)]
    assert set(big) == {"Dangerous"}


def test_choice_meets_the_targets_within_the_accuracy_budget() -> None:
    decision, true = _noisy_decisions(1)
    plain = CLASSES[vote(decision, 4)]
    assert _miss(true, plain, "Dangerous") > 0.2  # the problem the operating point solves
    point = choose_operating_point(decision, true, CLASSES, 0.12, 0.3, 0.05)
    assert point.met and point.dangerous_bias > 0
    offsets = pair_offsets(CLASSES, point.dangerous_bias, point.risky_bias)
    pred = CLASSES[vote(decision + offsets, 4)]
    assert _miss(true, pred, "Dangerous") <= 0.12
    assert _miss(true, pred, "Alert") <= 0.3
    assert np.mean(pred == true) >= np.mean(plain == true) - 0.05
    assert point.calibration["miss"]["Dangerous"] == pytest.approx(_miss(true, pred, "Dangerous"))
    # and it transfers to fresh states of the same kind (what the evaluation then measures)
    fresh, fresh_true = _noisy_decisions(2)
    fresh_pred = CLASSES[vote(fresh + offsets, 4)]
    assert _miss(fresh_true, fresh_pred, "Dangerous") < _miss(
        fresh_true, CLASSES[vote(fresh, 4)], "Dangerous"
    )


def test_unreachable_targets_are_reported_and_the_budget_holds() -> None:
    decision, true = _noisy_decisions(3)
    plain_accuracy = np.mean(CLASSES[vote(decision, 4)] == true)
    point = choose_operating_point(decision, true, CLASSES, 0.001, 0.001, 0.01)
    assert point.met is False
    assert point.calibration["accuracy"] >= plain_accuracy - 0.01 - 1e-12
    assert "NOT met" in point.describe()
    # no budget: nothing that costs accuracy
    strict = choose_operating_point(decision, true, CLASSES, 0.001, 0.001, 0.0)
    assert strict.calibration["accuracy"] >= plain_accuracy - 1e-12
    assert {strict.dangerous_bias, strict.risky_bias} <= set(BIASES)


def test_the_choice_never_warns_of_more_safe_states_than_allowed() -> None:
    decision, true = _noisy_decisions(4)
    safe = ~np.isin(true, ("Dangerous", "Alert"))

    def false_warning(point: OperatingPoint) -> float:
        offsets = pair_offsets(CLASSES, point.dangerous_bias, point.risky_bias)
        pred = CLASSES[vote(decision + offsets, 4)]
        return float(np.mean(np.isin(pred[safe], ("Dangerous", "Alert"))))

    free = choose_operating_point(decision, true, CLASSES, 0.01, 0.01, 0.2)
    assert false_warning(free) > 0.05  # unreachable targets: the budget lets it warn a lot
    capped = choose_operating_point(
        decision, true, CLASSES, 0.01, 0.01, 0.2, max_false_warning=0.05
    )
    assert false_warning(capped) <= 0.05 < false_warning(free)
    assert capped.calibration["false_warning"] == pytest.approx(false_warning(capped))
    assert capped.calibration["targets"]["max_false_warning"] == 0.05
    # a cap even the plain vote exceeds leaves the plain vote
    none = choose_operating_point(decision, true, CLASSES, 0.01, 0.01, 0.2, max_false_warning=1e-6)
    assert (none.dangerous_bias, none.risky_bias) == (0.0, 0.0)


def test_nothing_to_calibrate_is_the_plain_vote() -> None:
    point = choose_operating_point(np.zeros((0, 6)), np.zeros(0, str), CLASSES, 0.04, 0.12, 0.03)
    assert (point.dangerous_bias, point.risky_bias) == (0.0, 0.0)


@pytest.fixture(scope="module")
def fitted() -> tuple[object, LevelClassifier, np.ndarray, Params]:
    features = crossing_features(40, frames=18, seed=5)
    params = small_risk_params()
    found = discover_levels(features, params.risk.clustering, 0)
    states = features[["x", "y", "vx", "vy", "ttc"]].to_numpy(float)
    levels = found.labels["level"].to_numpy().astype(str)
    phi = fit_classifier(states, levels, "linear", params.risk.classifier, 0,
                         ("x", "y", "vx", "vy", "ttc"))  # fmt: skip
    return features, phi, levels, params


def test_classifier_saves_and_serves_its_operating_point(tmp_path: Path, fitted) -> None:
    features, phi, levels, params = fitted
    states = features[["x", "y", "vx", "vy", "ttc"]].to_numpy(float)
    raw = phi.decision_function(states)
    point = calibrate(phi, features, levels, params)
    assert point.calibration["n"] > 0
    phi.set_operating_point(OperatingPoint(1.5, 0.5, point.met, point.calibration))
    try:
        assert np.allclose(phi.decision_function(states, biased=False), raw)
        assert not np.allclose(phi.decision_function(states), raw)
        phi.save(tmp_path, "phi_all")
        loaded = LevelClassifier.load(tmp_path, "phi_all")
        assert loaded.operating_point is not None
        assert loaded.operating_point.dangerous_bias == 1.5
        assert (loaded.predict(states) == phi.predict(states)).all()
        shifted = phi.predict(states)
        plain = phi.set_operating_point(None).predict(states)
        assert np.sum(shifted == "Dangerous") >= np.sum(plain == "Dangerous")
    finally:
        phi.set_operating_point(None)


def test_evaluation_reports_the_folds_operating_points() -> None:
    features = crossing_features(70, frames=18, seed=11)
    results = {}
    for enabled in (True, False):
        params = small_risk_params(
            operating_point={"enabled": enabled, "max_dangerous_miss": 0.01,
                             "max_alert_miss": 0.01, "max_accuracy_cost": 0.05},
        )  # fmt: skip
        definition = discover_levels(features, params.risk.clustering, 0).definition("synthetic")
        results[enabled], _ = evaluate_risk(
            features, definition, params, "linear", None, "cv", views=("runtime",)
        )
    on, off = results[True], results[False]
    assert off["operating_point"]["enabled"] is False and len(off["operating_point"]) == 2
    points = on["operating_point"]
    assert points["enabled"] and points["folds"] == 3 and len(points["dangerous_bias"]) == 3
    # tight targets move the vote towards the risky levels on the test folds too
    risky = [LEVELS.index(level) for level in ("Dangerous", "Alert")]
    called = np.asarray(on["confusion"])[:, risky].sum()
    assert called >= np.asarray(off["confusion"])[:, risky].sum()
    # what it costs is reported beside: the plain vote on the same predicted states
    assert "plain_vote" in on and "plain_vote" not in off
    assert on["plain_vote"]["accuracy"] == pytest.approx(off["accuracy"])
    assert on["false_warning"] >= on["plain_vote"]["false_warning"]
    assert 0 <= on["baselines"]["cv"]["false_warning"] <= 1


@pytest.mark.parametrize("bad", [float("nan"), -50.0, "2", [1.0], True])
def test_a_malformed_saved_operating_point_is_refused(tmp_path: Path, fitted, bad) -> None:
    import json

    from prlp.errors import InputError

    _features, phi, _levels, _params = fitted
    phi.save(tmp_path, "phi_all")
    meta_path = tmp_path / "phi_all.json"
    meta = json.loads(meta_path.read_text())
    meta["operating_point"] = {"dangerous_bias": bad, "risky_bias": 0.0}
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"phi_all\.json.*dangerous_bias"):
        LevelClassifier.load(tmp_path, "phi_all")
    meta["operating_point"] = "lean towards Dangerous"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="must be a mapping"):
        LevelClassifier.load(tmp_path, "phi_all")


def test_probabilities_stay_the_svms_own(fitted) -> None:
    from prlp.risk.training import fit_classifier

    features, _phi, levels, params = fitted
    states = features[["x", "y", "vx", "vy", "ttc"]].to_numpy(float)
    phi = fit_classifier(states, levels, "linear", params.risk.classifier, 0,
                         ("x", "y", "vx", "vy", "ttc"), platt=True)  # fmt: skip
    plain_levels, plain_proba = phi.predict_with_proba(states)
    phi.set_operating_point(OperatingPoint(dangerous_bias=4.0, risky_bias=2.0))
    levels_shifted, proba = phi.predict_with_proba(states)
    np.testing.assert_allclose(proba, plain_proba)  # calibrated beliefs are not shifted
    assert (levels_shifted == phi.predict(states)).all()  # the decision is
    assert np.sum(levels_shifted == "Dangerous") > np.sum(plain_levels == "Dangerous")


def test_summary_of_folds_without_calibration_is_json_safe() -> None:
    import json

    from prlp.risk.operating_point import summarise_points

    empty = OperatingPoint(calibration={"n": 0})
    summary = summarise_points([empty, empty])
    assert summary["training_miss_mean"] == {"Dangerous": None, "Alert": None}
    json.dumps(summary, allow_nan=False)
