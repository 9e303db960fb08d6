"""Promotion gate decision (pure), retry policy, metrics flattening and lineage (no server)."""

from __future__ import annotations

import json
import math

import pytest
from test_registry_support import risk_metrics

from prlp.config import GateParams, MlflowParams
from prlp.errors import InputError
from prlp.registry.client import RegistryUnavailableError, with_retries
from prlp.registry.gate import GateMetrics, decide
from prlp.registry.tracking import (
    audit_id_from_lock,
    dataset_metrics,
    dvc_lock_hashes,
    headline_metrics,
)

GATE = GateParams(
    max_dangerous_error=0.05, max_alert_error=0.15, error_tolerance=0.005, max_accuracy_drop=0.01
)


def metrics(dangerous: float, alert: float, accuracy: float, **kw) -> GateMetrics:
    return GateMetrics.from_risk_metrics(risk_metrics(dangerous, alert, accuracy, **kw))


def test_first_model_meeting_thresholds_is_promoted():
    d = decide(metrics(0.02, 0.10, 0.9), None, GATE, version="1")
    assert d.promote and "no champion" in d.reason
    assert d.tags()["prlp.gate.decision"] == "promoted"


def test_dangerous_miss_rate_above_threshold_is_rejected():
    d = decide(metrics(0.07, 0.10, 0.95), None, GATE, version="2")
    assert not d.promote
    assert "Dangerous miss rate" in d.reason and "0.0700" in d.reason
    failed = [c for c in d.checks if not c.passed]
    assert [c.name for c in failed] == ["Dangerous miss rate < threshold"]


def test_threshold_is_strict():
    assert not decide(metrics(0.05, 0.10, 0.9), None, GATE).promote
    assert not decide(metrics(0.02, 0.15, 0.9), None, GATE).promote


def test_candidate_beating_champion_is_promoted():
    d = decide(metrics(0.01, 0.05, 0.93), metrics(0.03, 0.10, 0.90), GATE, champion_version="1")
    assert d.promote and "champion 1" in d.reason
    assert len(d.checks) == 5  # two thresholds + two miss rates vs champion + accuracy


def test_worse_than_champion_beyond_tolerance_is_rejected():
    champion = metrics(0.01, 0.05, 0.93)
    d = decide(metrics(0.02, 0.05, 0.93), champion, GATE, champion_version="4")
    assert not d.promote and "champion + tolerance" in d.reason
    d = decide(metrics(0.01, 0.05, 0.915), champion, GATE, champion_version="4")
    assert not d.promote and "accuracy" in d.reason


def test_tie_within_tolerance_promotes_the_candidate():
    champion = metrics(0.020, 0.100, 0.900)
    exact = decide(metrics(0.020, 0.100, 0.900), champion, GATE, champion_version="3")
    at_edge = decide(metrics(0.025, 0.105, 0.890), champion, GATE, champion_version="3")
    assert exact.promote and at_edge.promote
    assert "ties go to the candidate" in exact.reason
    just_beyond = decide(metrics(0.0251, 0.100, 0.900), champion, GATE, champion_version="3")
    assert not just_beyond.promote


@pytest.mark.parametrize(
    "risk",
    [
        {},
        {"kitti": {"accuracy": 0.9, "error": {"Alert": 0.1}}},
        {"kitti": {"accuracy": 0.9, "error": {"Dangerous": 0.01}}},
        {"kitti": {"accuracy": 0.9, "error": {"Dangerous": None, "Alert": 0.1}}},
        {"kitti": {"accuracy": float("nan"), "error": {"Dangerous": 0.01, "Alert": 0.1}}},
        {"kitti": {"error": {"Dangerous": 0.01, "Alert": 0.1}}},
    ],
)
def test_incomplete_metrics_are_never_promoted(risk):
    d = decide(GateMetrics.from_risk_metrics(risk), None, GATE)
    assert not d.promote and "incomplete metrics" in d.reason


def test_every_dataset_must_pass():
    both = GateMetrics.from_risk_metrics(
        {
            **risk_metrics(0.01, 0.1, 0.9, datasets=("kitti",)),
            **risk_metrics(0.09, 0.1, 0.9, datasets=("vci-dut",)),
        }
    )
    d = decide(both, None, GATE)
    assert not d.promote and d.reason.startswith("failed: vci-dut Dangerous")


def test_different_audit_sets_are_not_compared():
    cand = GateMetrics.from_risk_metrics(risk_metrics(0.01, 0.1, 0.9), audit_id="new")
    champ = GateMetrics.from_risk_metrics(risk_metrics(0.02, 0.1, 0.9), audit_id="old")
    d = decide(cand, champ, GATE, champion_version="7")
    assert not d.promote and "re-evaluate the champion" in d.reason


def test_metrics_roundtrip_through_tag_json():
    m = GateMetrics.from_risk_metrics(risk_metrics(0.01, 0.1, 0.9), audit_id="a1")
    again = GateMetrics.from_json(m.to_json())
    assert again == m
    nan = GateMetrics.from_json(GateMetrics.from_risk_metrics({"k": {}}).to_json())
    assert math.isnan(nan.datasets["k"].accuracy)


def test_markdown_and_tags_carry_the_numbers():
    d = decide(
        metrics(0.07, 0.1, 0.9), metrics(0.01, 0.1, 0.9), GATE, version="9", champion_version="8"
    )
    md = d.to_markdown()
    assert "version 9 rejected" in md and "| kitti | Dangerous miss rate < threshold | 0.0700" in md
    numbers = json.loads(d.tags()["prlp.gate.numbers"])
    assert numbers["champion"]["datasets"]["kitti"]["dangerous_error"] == 0.01
    assert d.tags()["prlp.gate.champion_before"] == "8"


def test_retries_back_off_then_raise_one_clear_error():
    import requests

    sleeps: list[float] = []
    calls = []

    def down():
        calls.append(1)
        raise requests.exceptions.ConnectionError("Connection refused")

    with pytest.raises(RegistryUnavailableError, match=r"http://x unreachable.*after 4 attempt"):
        with_retries(down, "log", MlflowParams(retries=3, backoff_s=0.5), "http://x", sleeps.append)
    assert len(calls) == 4 and sleeps == [0.5, 1.0, 2.0]


def test_non_transient_errors_are_not_retried():
    calls = []

    def bad():
        calls.append(1)
        raise ValueError("bad request")

    with pytest.raises(ValueError):
        with_retries(bad, "log", MlflowParams(retries=3, backoff_s=0), "u", lambda s: None)
    assert len(calls) == 1


def test_dataset_metrics_flattening(tmp_path):
    from test_registry_support import write_metrics_dir

    from prlp.registry.tracking import read_metrics

    m = read_metrics(write_metrics_dir(tmp_path / "m", risk_metrics(0.02, 0.1, 0.9)))
    flat = dataset_metrics(m, "kitti")
    assert flat["trajectory.ade.lstm"][0] == (0.1, 1) and len(flat["trajectory.ade.lstm"]) == 8
    assert flat["trajectory.ade.lstm.at_t_pred"] == [(0.5, 0)]
    assert flat["risk.error.dangerous"] == [(0.02, 0)]
    assert flat["risk.confusion.alert.alert"] == [(30.0, 0)]
    assert flat["classifier.all.gaussian.obs_per_s"] == [(3e4, 0)]
    assert flat["clustering.silhouette.kpca_kmc"] == [(0.41, 0)]
    assert flat["clustering.bic"] == [(11.0, 2), (9.5, 3)]
    head = headline_metrics(m, "kitti")
    assert head["kitti.risk.error.dangerous"] == 0.02 and "kitti.risk.accuracy" in head


def test_dvc_lock_hashes_and_audit_id(tmp_path):
    lock = tmp_path / "dvc.lock"
    lock.write_text(
        "schema: '2.0'\nstages:\n  evaluate:\n    cmd: prlp risk evaluate\n    deps:\n"
        "    - path: data/processed/features.parquet\n      hash: md5\n      md5: abc123\n"
        "    - path: models/lstm.pt\n      md5: fff\n    outs:\n    - path: metrics/risk.json\n"
        "      md5: 999\n"
    )
    hashes = dvc_lock_hashes(lock)
    assert hashes["evaluate.dep.data/processed/features.parquet"] == "abc123"
    assert hashes["evaluate.out.metrics/risk.json"] == "999"
    audit = audit_id_from_lock(hashes)
    changed_model = {**hashes, "evaluate.dep.models/lstm.pt": "000"}
    assert (
        audit and audit_id_from_lock(changed_model) == audit
    )  # models do not change the audit set
    assert dvc_lock_hashes(tmp_path / "absent.lock") == {}
    (tmp_path / "bad.lock").write_text("just text")
    with pytest.raises(InputError, match=r"bad\.lock"):
        dvc_lock_hashes(tmp_path / "bad.lock")
