"""Promotion gate decision (pure), retry policy, metrics flattening and lineage (no server)."""

from __future__ import annotations

import json
import math

import pytest
from test_registry_support import DATASETS, gate_metrics, naming, risk_metrics

from prlp.config import GateParams, MlflowParams
from prlp.errors import InputError
from prlp.registry.client import RegistryUnavailableError, with_retries
from prlp.registry.gate import GateMetrics, decide
from prlp.registry.run_metrics import dataset_metrics, headline_metrics
from prlp.registry.tracking import audit_id_from_lock, dvc_lock_hashes, recipe_id_from_lock

GATE = GateParams(
    max_dangerous_error=0.05, max_alert_error=0.15, error_tolerance=0.005, max_accuracy_drop=0.01
)


def metrics(dangerous: float, alert: float, accuracy: float, **kw) -> GateMetrics:
    return gate_metrics(dangerous, alert, accuracy, **kw)


def test_first_model_meeting_thresholds_is_promoted():
    d = decide(metrics(0.02, 0.10, 0.9), None, GATE, version="1")
    assert d.promote and "no champion" in d.reason
    assert d.tags()["prlp.gate.decision"] == "promoted"


def test_dangerous_miss_rate_above_threshold_is_rejected():
    d = decide(metrics(0.07, 0.10, 0.95), None, GATE, version="2")
    assert not d.promote
    assert "Dangerous miss rate" in d.reason and "0.0700" in d.reason
    failed = [c for c in d.checks if not c.passed]
    assert [c.name for c in failed] == ["Dangerous miss rate < threshold"] * len(DATASETS)


def test_threshold_is_strict():
    assert not decide(metrics(0.05, 0.10, 0.9), None, GATE).promote
    assert not decide(metrics(0.02, 0.15, 0.9), None, GATE).promote


def test_candidate_beating_champion_is_promoted():
    d = decide(metrics(0.01, 0.05, 0.93), metrics(0.03, 0.10, 0.90), GATE, champion_version="1")
    assert d.promote and "champion 1" in d.reason
    # per dataset: three thresholds (two miss rates, false warnings) + accuracy floor + two
    # support minimums, two miss rates and accuracy against the best baseline, two miss rates,
    # false warnings and accuracy against the champion
    assert len(d.checks) == 13 * len(DATASETS)


@pytest.mark.parametrize(
    ("dangerous_row", "passes"),
    [([0, 0, 2, 0], False), ([0, 0, 59, 0], False), ([1, 0, 59, 0], True), (None, False)],
)
def test_miss_rates_measured_on_too_few_true_states_are_not_evidence(dangerous_row, passes):
    # Two true Dangerous states, both caught, give a miss rate of 0: no proof of a rate < 5 %.
    risk = risk_metrics(0.0, 0.05, 0.95)
    for entry in risk.values():
        if dangerous_row is None:
            del entry["confusion"]  # support unknown: refused, never assumed
        else:
            entry["confusion"][2] = dangerous_row
    d = decide(GateMetrics.from_risk_metrics(risk, clustering=naming()), None, GATE)
    assert d.promote is passes, d.reason
    if not passes:
        assert "true Dangerous states scored >= minimum" in d.reason
    stored = GateMetrics.from_json(
        GateMetrics.from_risk_metrics(risk, clustering=naming()).to_json()
    )
    assert decide(stored, None, GATE).promote is passes  # a re-check reads the recorded support


def test_a_warning_that_cries_wolf_is_never_promoted():
    # Low miss rates bought by calling safe states risky: refused on the absolute limit, even
    # though the baselines (classified by the same biased classifier) do not beat it.
    d = decide(metrics(0.0, 0.0, 0.9, false_warning=0.30), None, GATE, version="2")
    assert not d.promote
    assert "false-warning rate < threshold 0.3000 vs 0.1500: FAILED" in d.reason
    assert decide(metrics(0.0, 0.0, 0.9, false_warning=0.149), None, GATE).promote
    assert not decide(metrics(0.0, 0.0, 0.9, false_warning=0.15), None, GATE).promote  # strict
    # Against the champion: at most its rate + the tolerance.
    champion = metrics(0.01, 0.05, 0.9, false_warning=0.05)
    worse = decide(metrics(0.01, 0.05, 0.9, false_warning=0.06), champion, GATE)
    assert not worse.promote and "false-warning rate <= champion + tolerance" in worse.reason
    assert decide(metrics(0.01, 0.05, 0.9, false_warning=0.055), champion, GATE).promote


def test_a_candidate_must_report_its_false_warnings_but_an_older_champion_may_lack_them():
    risk = risk_metrics(0.01, 0.05, 0.9)
    for entry in risk.values():
        del entry["false_warning"]
    bare = GateMetrics.from_risk_metrics(risk, clustering=naming())
    d = decide(bare, None, GATE)
    assert not d.promote and "incomplete metrics (kitti: false_warning" in d.reason
    # A champion registered before the rule: its tag has no false-warning number. It stays a
    # valid champion; only that comparison is left out (the absolute limit still applies).
    tag = json.loads(metrics(0.01, 0.05, 0.9).to_json())
    for entry in tag["datasets"].values():
        del entry["false_warning"]  # the tag as written before the rule
    old = GateMetrics.from_json(json.dumps(tag))
    assert all(math.isnan(m.false_warning) for m in old.datasets.values())
    assert not any(m.false_warning_recorded for m in old.datasets.values())
    d = decide(metrics(0.01, 0.05, 0.9), old, GATE, champion_version="3")
    assert d.promote and "champion 3" in d.reason
    assert not any("false-warning rate <= champion" in c.name for c in d.checks)
    assert "false-warning comparison was left out on kitti, vci-dut" in d.reason
    assert GateMetrics.from_json(old.to_json()) == old  # stays "not recorded" through the tag


@pytest.mark.parametrize("recorded", ['"0.01"', "1e400", "null", "true", "-0.1"])
def test_a_champion_whose_recorded_false_warnings_are_broken_is_invalid(recorded):
    # A present but broken value is not "recorded before the rule": the comparison must not be
    # skipped silently; the champion is invalid until an audited re-gate.
    tag = json.loads(metrics(0.01, 0.05, 0.9, false_warning=0.01).to_json())
    text = json.dumps(tag).replace('"false_warning": 0.01', f'"false_warning": {recorded}')
    champion = GateMetrics.from_json(text)
    d = decide(metrics(0.01, 0.05, 0.9, false_warning=0.14), champion, GATE, champion_version="5")
    assert not d.promote and "champion 5 has invalid recorded numbers" in d.reason


@pytest.mark.parametrize("entry", ['["accuracy", 0.95]', "null", '"0.95"', "7"])
def test_a_champion_dataset_entry_that_is_not_an_object_makes_it_invalid(entry):
    # Dropping the entry would leave the champion one dataset short, and the comparison on
    # that dataset would be skipped without a word: a worse candidate was promoted.
    tag = json.loads(metrics(0.01, 0.05, 0.95, datasets=("kitti", "vci-dut")).to_json())
    tag["datasets"]["vci-dut"] = json.loads(entry)
    champion = GateMetrics.from_json(json.dumps(tag))
    assert set(champion.datasets) == {"kitti", "vci-dut"}
    worse = metrics(0.01, 0.05, 0.70, datasets=("kitti", "vci-dut"))
    d = decide(worse, champion, GATE, champion_version="5")
    assert not d.promote and "champion 5 has invalid recorded numbers on vci-dut" in d.reason


def test_the_numbers_tag_is_always_valid_json():
    many = tuple(f"dataset-{i}" for i in range(12))
    cand = metrics(0.01, 0.05, 0.9, datasets=many)
    d = decide(cand, metrics(0.01, 0.05, 0.9, datasets=many), GATE, champion_version="1")
    tag = d.tags()["prlp.gate.numbers"]
    assert len(tag) <= 5000
    content = json.loads(tag)  # never cut mid-JSON
    assert "omitted" in content or content["checks"].startswith("omitted")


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
        },
        clustering=naming(),
    )
    d = decide(both, None, GATE)
    assert not d.promote and d.reason.startswith("failed: vci-dut Dangerous")


def test_different_audit_sets_are_not_compared():
    cand = metrics(0.01, 0.1, 0.9, audit_id="new")
    champ = metrics(0.02, 0.1, 0.9, audit_id="old")
    d = decide(cand, champ, GATE, champion_version="7")
    assert not d.promote and "re-evaluate the champion" in d.reason


def test_metrics_roundtrip_through_tag_json():
    m = metrics(0.01, 0.1, 0.9, audit_id="a1")
    again = GateMetrics.from_json(m.to_json())
    assert again == m and again.datasets["kitti"].naming_ok is True
    nan = GateMetrics.from_json(GateMetrics.from_risk_metrics({"k": {}}).to_json())
    assert math.isnan(nan.datasets["k"].accuracy)


def test_markdown_and_tags_carry_the_numbers():
    d = decide(
        metrics(0.07, 0.1, 0.9), metrics(0.01, 0.1, 0.9), GATE, version="9", champion_version="8"
    )
    md = d.to_markdown()
    assert "version 9 rejected" in md and "| kitti | Dangerous miss rate < threshold | 0.0700" in md
    numbers = json.loads(d.tags()["prlp.gate.numbers"])
    assert "| kitti | accuracy >= floor | 0.9000 | 0.5000 | ok |" in md
    assert numbers["champion"]["datasets"]["kitti"]["dangerous_error"] == 0.01
    assert d.tags()["prlp.gate.champion_before"] == "8"


# --- probes of issue 17 (each was promoted, or jammed the gate, before the checks) -----------


def test_a_dataset_the_champion_lacks_cannot_skip_the_comparison():
    """0.50 on an easy dataset was promoted over a KITTI champion at 0.90."""
    champ = metrics(0.01, 0.05, 0.90, datasets=("kitti",))
    easy = metrics(0.01, 0.05, 0.50, datasets=("easy",))
    d = decide(easy, champ, GATE, champion_version="1")
    assert not d.promote and "missing dataset(s) kitti" in d.reason
    # params.datasets must be covered too, with or without a champion
    d = decide(metrics(0.01, 0.05, 0.9, datasets=("kitti",)), None, GATE, required=DATASETS)
    assert not d.promote and "missing dataset(s) vci-dut" in d.reason
    assert decide(metrics(0.01, 0.05, 0.9), None, GATE, required=DATASETS).promote


@pytest.mark.parametrize(
    ("dangerous", "alert", "accuracy", "bad"),
    [(-0.5, 0.1, 0.9, "dangerous_error -0.5"), (0.01, 0.1, 5.0, "accuracy 5"),
     (0.01, 1.5, 0.9, "alert_error 1.5"), (0.01, 0.1, -0.1, "accuracy -0.1")],
)  # fmt: skip
def test_numbers_out_of_range_are_rejected(dangerous, alert, accuracy, bad):
    d = decide(metrics(dangerous, alert, accuracy), None, GATE)
    assert not d.promote and "out of range [0, 1]" in d.reason and bad in d.reason


def test_a_champion_with_impossible_numbers_blocks_until_an_audited_regate():
    """A champion at accuracy 5.0 rejected every later candidate, even a perfect one."""
    jammed = GateMetrics.from_json(metrics(0.0, 0.0, 0.9).to_json().replace("0.9", "5.0"))
    assert jammed.datasets["kitti"].accuracy == 5.0
    perfect = metrics(0.0, 0.0, 1.0)
    d = decide(perfect, jammed, GATE, champion_version="3")
    assert not d.promote and "invalid recorded numbers" in d.reason and "regate" in d.reason
    r = decide(perfect, jammed, GATE, champion_version="3", regate=True, required=DATASETS)
    assert r.promote and r.reason.startswith("re-gate")
    # a re-gate still applies every absolute rule
    assert not decide(metrics(0.2, 0.0, 1.0), jammed, GATE, regate=True).promote
    assert not decide(metrics(0.0, 0.0, 0.3), jammed, GATE, regate=True).promote


@pytest.mark.parametrize("value", ["0.9", True, False, [0.9], {"v": 0.9}, None])
def test_strings_and_booleans_are_not_numbers(value):
    risk = risk_metrics(0.01, 0.1, 0.9)
    risk["kitti"]["accuracy"] = value
    d = decide(GateMetrics.from_risk_metrics(risk, clustering=naming()), None, GATE)
    assert not d.promote and "incomplete metrics (kitti: accuracy)" in d.reason
    risk = risk_metrics(0.01, 0.1, 0.9)
    risk["vci-dut"]["error"]["Dangerous"] = value
    d = decide(GateMetrics.from_risk_metrics(risk, clustering=naming()), None, GATE)
    assert not d.promote and "vci-dut: dangerous_error" in d.reason


def test_accuracy_floor_is_absolute():
    d = decide(metrics(0.01, 0.05, 0.30), None, GATE)
    assert not d.promote and "accuracy >= floor" in d.reason
    assert decide(metrics(0.01, 0.05, GATE.min_accuracy), None, GATE).promote  # inclusive
    # a champion at 0.30 does not lower the floor
    low = metrics(0.01, 0.05, 0.30)
    assert not decide(metrics(0.01, 0.05, 0.30), low, GATE, champion_version="1").promote


@pytest.mark.parametrize("clustering", [None, {}, naming(ok=False), naming(("kitti",))])
def test_unconfirmed_level_names_are_never_promoted(clustering):
    cand = GateMetrics.from_risk_metrics(risk_metrics(0.01, 0.05, 0.95), clustering=clustering)
    d = decide(cand, None, GATE)
    assert not d.promote and "risk-level names not confirmed" in d.reason
    assert "vci-dut" in d.reason


def _contradicting(kind: str) -> dict:
    clustering = naming()
    entry = clustering["vci-dut"]
    if kind == "missing":
        entry["naming"]["missing"] = ["Dangerous"]  # "ok" although a level has no cluster
    elif kind == "levels":
        del entry["levels"]["Dangerous"]  # "ok" although no level is called Dangerous
    elif kind == "malformed":
        entry["k"] = "four"  # the entry does not parse
    elif kind == "k":
        entry["k"] = 2  # four names on a two-cluster partition
    elif kind == "shared":
        for level in entry["levels"].values():
            level["cluster"] = 0  # every name on one cluster
    elif kind == "null":
        entry["levels"] = dict.fromkeys(entry["levels"])
    else:
        entry["naming"]["ok"] = "true"  # a string is not a verdict
    return clustering


@pytest.mark.parametrize(
    "kind", ["missing", "levels", "malformed", "string", "k", "shared", "null"]
)
def test_a_naming_verdict_that_contradicts_its_entry_is_not_confirmed(kind):
    cand = GateMetrics.from_risk_metrics(
        risk_metrics(0.01, 0.05, 0.95), clustering=_contradicting(kind)
    )
    assert cand.datasets["kitti"].naming_ok is True
    assert not cand.datasets["vci-dut"].naming_ok
    d = decide(cand, None, GATE)
    assert not d.promote and "risk-level names not confirmed" in d.reason


def test_gate_reads_the_runtime_view_not_the_paper_view():
    risk = risk_metrics(0.09, 0.1, 0.9)  # runtime view fails the Dangerous threshold
    for ds in risk:
        risk[ds]["views"] = {"paper": {"accuracy": 0.99, "error": {"Dangerous": 0.0, "Alert": 0}}}
    risk["views"] = {"paper": risk_metrics(0.0, 0.0, 0.99)}  # a top-level view key is no dataset
    cand = GateMetrics.from_risk_metrics(risk, clustering=naming())
    assert set(cand.datasets) == set(DATASETS)
    d = decide(cand, None, GATE)
    assert not d.promote and "Dangerous miss rate" in d.reason and "0.0900" in d.reason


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

    from prlp.registry.run_metrics import read_metrics

    m = read_metrics(write_metrics_dir(tmp_path / "m", risk_metrics(0.02, 0.1, 0.9)))
    flat = dataset_metrics(m, "kitti")
    assert flat["trajectory.ade.lstm"][0] == (0.1, 1) and len(flat["trajectory.ade.lstm"]) == 8
    assert flat["trajectory.ade.lstm.at_t_pred"] == [(0.3, 0)]  # ADE at t_pred, 3 frames
    assert flat["risk.error.dangerous"] == [(0.02, 0)]
    assert flat["risk.confusion.alert.alert"] == [(300.0, 0)]
    assert flat["classifier.all.gaussian.obs_per_s"] == [(3e4, 0)]
    assert flat["classifier.operating_point.dangerous_bias"] == [(2.0, 0)]
    assert flat["classifier.operating_point.training_miss.dangerous"] == [(0.03, 0)]
    assert not any(key.startswith("classifier.operating_point.calibration") for key in flat)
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


def _with_baselines(cand: dict, **baseline: dict) -> dict:
    """``risk_metrics`` content whose baselines are replaced (cv / persistence entries)."""
    for entry in cand.values():
        entry["baselines"] = baseline
    return cand


def _gate_risk(risk: dict) -> GateMetrics:
    return GateMetrics.from_risk_metrics(risk, clustering=naming(DATASETS))


def test_candidate_a_baseline_beats_on_accuracy_is_rejected():
    cv = {"accuracy": 0.95, "error": {"Dangerous": 0.04, "Alert": 0.12}}
    risk = _with_baselines(risk_metrics(0.01, 0.05, 0.93), cv=cv, persistence=cv)
    d = decide(_gate_risk(risk), None, GATE)
    assert not d.promote and "accuracy >= best baseline" in d.reason
    assert {c.name for c in d.checks if not c.passed} == {"accuracy >= best baseline"}


def test_candidate_missing_more_dangerous_than_a_baseline_is_rejected():
    # constant velocity misses fewer Dangerous states than the model: the model is not served
    cv = {"accuracy": 0.80, "error": {"Dangerous": 0.004, "Alert": 0.30}}
    persistence = {"accuracy": 0.70, "error": {"Dangerous": 0.20, "Alert": 0.30}}
    risk = _with_baselines(risk_metrics(0.02, 0.05, 0.93), cv=cv, persistence=persistence)
    d = decide(_gate_risk(risk), None, GATE)
    failed = {c.name for c in d.checks if not c.passed}
    assert not d.promote and failed == {"Dangerous miss rate <= best baseline + tolerance"}
    check = next(c for c in d.checks if c.name.startswith("Dangerous miss rate <= best"))
    assert check.limit == pytest.approx(0.004 + GATE.error_tolerance)


def test_within_tolerance_of_the_best_baseline_is_promoted():
    cv = {"accuracy": 0.93, "error": {"Dangerous": 0.018, "Alert": 0.05}}
    risk = _with_baselines(risk_metrics(0.02, 0.05, 0.93), cv=cv, persistence=cv)
    assert decide(_gate_risk(risk), None, GATE).promote


@pytest.mark.parametrize("baselines", [{}, {"cv": "0.9"}, {"cv": {"accuracy": "0.9"}}])
def test_candidate_without_baseline_numbers_is_rejected(baselines):
    risk = _with_baselines(risk_metrics(0.01, 0.05, 0.93), **baselines)
    d = decide(_gate_risk(risk), None, GATE)
    assert not d.promote and "best baseline" in d.reason


@pytest.mark.parametrize("baselines", [{}, {"cv": {"accuracy": 0.9}}])
def test_a_refusal_on_missing_numbers_is_written_as_strict_json(baselines, tmp_path):
    from prlp.io import read_json, write_json

    risk = _with_baselines(risk_metrics(0.01, 0.05, 0.93), **baselines)
    d = decide(_gate_risk(risk), None, GATE)
    assert not d.promote and any(not math.isfinite(c.limit) for c in d.checks)
    write_json(d.numbers(), tmp_path / "gate.json")  # the run report's gate.json: no NaN
    written = read_json(tmp_path / "gate.json")["checks"]
    assert [c["limit"] for c in written] == [
        c.limit if math.isfinite(c.limit) else None for c in d.checks
    ]


@pytest.mark.parametrize(
    "baselines",
    [
        {"persistence": {"accuracy": 0.6, "error": {"Dangerous": 0.04, "Alert": 0.14}}},  # no cv
        {"CV": {"accuracy": 0.95, "error": {"Dangerous": 0.005, "Alert": 0.01}},
         "persistence": {"accuracy": 0.6, "error": {"Dangerous": 0.04, "Alert": 0.14}}},
        {"cv": {"accuracy": -3, "error": {"Dangerous": 7, "Alert": 9}},
         "persistence": {"accuracy": -3, "error": {"Dangerous": 7, "Alert": 9}}},
    ],
)  # fmt: skip
def test_leaving_out_or_corrupting_a_baseline_does_not_lower_the_bar(baselines):
    risk = _with_baselines(risk_metrics(0.04, 0.14, 0.80), **baselines)
    d = decide(_gate_risk(risk), None, GATE)
    assert not d.promote and "best baseline" in d.reason


def test_a_champion_without_readable_numbers_blocks_until_a_regate():
    d = decide(metrics(0.04, 0.14, 0.6), GateMetrics(datasets={}), GATE, champion_version="1")
    assert not d.promote and "champion 1 has no readable recorded numbers" in d.reason
    assert decide(
        metrics(0.04, 0.14, 0.6), GateMetrics(datasets={}), GATE, regate=True
    ).promote  # the audited way out


def test_one_side_without_an_audit_id_is_not_compared():
    cand, champ = metrics(0.01, 0.1, 0.9, audit_id="a1"), metrics(0.02, 0.1, 0.9)
    for a, b in ((cand, champ), (champ, cand)):
        d = decide(a, b, GATE, champion_version="3")
        assert not d.promote and "re-evaluate the champion" in d.reason and "unknown" in d.reason


def test_an_integer_beyond_float_range_is_not_a_share():
    risk = risk_metrics(0.01, 0.05, 0.93)
    risk["kitti"]["accuracy"] = 10**400
    d = decide(_gate_risk(risk), None, GATE)
    assert not d.promote and "incomplete metrics (kitti: accuracy)" in d.reason


def test_a_failed_check_shows_the_digits_that_decided_it():
    d = decide(metrics(0.050004, 0.1, 0.9), None, GATE)
    assert "0.050004 vs 0.05: FAILED" in d.reason


def test_the_audit_id_covers_foreach_evaluate_stages_and_only_their_data(tmp_path):
    lock = {
        "evaluate@kitti.dep.data/processed/kitti/features.parquet": "aaaa",
        "evaluate@kitti.dep.data/metrics/kitti/trajectory.json": "1111",
        "evaluate@kitti.dep.models/kitti/clusters.json": "2222",
        "evaluate_lstm@kitti.dep.data/processed/kitti/features.parquet": "zzzz",
    }
    audit = audit_id_from_lock(lock)
    assert audit is not None
    new_data = {**lock, "evaluate@kitti.dep.data/processed/kitti/features.parquet": "bbbb"}
    assert audit_id_from_lock(new_data) != audit
    retrained = {
        **lock,
        "evaluate@kitti.dep.data/metrics/kitti/trajectory.json": "3333",
        "evaluate@kitti.dep.models/kitti/clusters.json": "4444",
        "evaluate_lstm@kitti.dep.data/processed/kitti/features.parquet": "yyyy",
    }
    assert audit_id_from_lock(retrained) == audit


def test_same_recipe_on_another_audit_set_is_a_tie_decided_on_the_thresholds():
    cand = metrics(0.03, 0.1, 0.9, audit_id="night2", recipe_id="r1")
    champ = metrics(0.01, 0.05, 0.95, audit_id="night1", recipe_id="r1")
    d = decide(cand, champ, GATE, champion_version="7")
    assert d.promote and "same recipe" in d.reason and "a tie" in d.reason
    assert not any("champion" in c.name for c in d.checks)  # no comparison with other data
    failing = metrics(0.07, 0.1, 0.9, audit_id="night2", recipe_id="r1")
    assert not decide(failing, champ, GATE, champion_version="7").promote  # thresholds stay
    other = metrics(0.03, 0.1, 0.9, audit_id="night2", recipe_id="r2")
    d = decide(other, champ, GATE, champion_version="7")
    assert not d.promote and "re-evaluate the champion" in d.reason
    same_audit = metrics(0.03, 0.1, 0.9, audit_id="night1", recipe_id="r2")
    d = decide(same_audit, champ, GATE, champion_version="7")
    assert not d.promote and "<= champion + tolerance" in d.reason  # compared: worse than 7
    assert GateMetrics.from_json(cand.to_json()) == cand


def test_the_recipe_id_follows_code_and_params_not_data(tmp_path):
    def lock(features: str, code: str, causal: float) -> str:
        return (
            "schema: '2.0'\nstages:\n  evaluate@kitti:\n    cmd: prlp risk evaluate x\n"
            f"    deps:\n    - path: data/processed/kitti/features.parquet\n      md5: {features}\n"
            f"    - path: models/kitti/clusters.json\n      md5: {features}m\n"
            f"    - path: prlp/risk\n      md5: {code}\n"
            "    params:\n      params.yaml:\n        features:\n"
            f"          causal_window_s: {causal}\n"
        )

    ids = {}
    for name, args in {
        "base": ("aaa", "c1", 1.0),
        "new data": ("bbb", "c1", 1.0),
        "new code": ("aaa", "c2", 1.0),
        "new params": ("aaa", "c1", 0.5),
    }.items():
        path = tmp_path / f"{name}.lock"
        path.write_text(lock(*args))
        ids[name] = recipe_id_from_lock(path)
    assert ids["base"] is not None and ids["new data"] == ids["base"]
    assert len({ids["base"], ids["new code"], ids["new params"]}) == 3
    assert recipe_id_from_lock(tmp_path / "absent.lock") is None


def test_a_new_reference_file_is_a_new_recipe(tmp_path):
    """The cluster stage reads data/reference; evaluate only reads its clusters (under models/).

    Same code, params and audit data but another level definition gives other metrics: the
    same-recipe tie rule must not apply, so the recipe id must change.
    """

    def lock(reference: str | None) -> str:
        cluster = (
            "  cluster@kitti:\n    cmd: prlp risk cluster x\n    deps:\n"
            f"    - path: data/reference\n      md5: {reference}.dir\n"
            if reference
            else ""
        )
        return (
            "schema: '2.0'\nstages:\n" + cluster + "  evaluate@kitti:\n"
            "    cmd: prlp risk evaluate x\n    deps:\n"
            "    - path: data/processed/kitti/features.parquet\n      md5: aaa\n"
            "    - path: models/kitti/clusters.json\n      md5: m1\n"
            "    - path: prlp/risk\n      md5: c1\n"
        )

    ids = {}
    for name, reference in {"r1": "r1", "r1 again": "r1", "r2": "r2", "none": None}.items():
        path = tmp_path / f"{name}.lock"
        path.write_text(lock(reference))
        ids[name] = recipe_id_from_lock(path)
    assert ids["r1"] == ids["r1 again"]
    assert len({ids["r1"], ids["r2"], ids["none"]}) == 3


def test_every_stage_and_the_numeric_libraries_are_part_of_the_recipe(tmp_path):
    """A new clustering command or classifier code, or another scikit-learn, is a new recipe."""

    def lock(cluster_cmd: str, svm_code: str, features: str) -> str:
        return (
            "schema: '2.0'\nstages:\n"
            f"  cluster@kitti:\n    cmd: {cluster_cmd}\n    deps:\n"
            f"    - path: data/processed/kitti/features.parquet\n      md5: {features}\n"
            f"  train_svm@kitti:\n    cmd: prlp risk train x\n    deps:\n"
            f"    - path: prlp/risk\n      md5: {svm_code}\n"
            "  evaluate@kitti:\n    cmd: prlp risk evaluate x\n    deps:\n"
            f"    - path: data/processed/kitti/features.parquet\n      md5: {features}\n"
        )

    ids = {}
    for name, args in {
        "base": ("prlp risk cluster x", "c1", "f1"),
        "new data": ("prlp risk cluster x", "c1", "f2"),
        "new cluster command": ("prlp risk cluster x --reference alt.json", "c1", "f1"),
        "new classifier code": ("prlp risk cluster x", "c2", "f1"),
    }.items():
        path = tmp_path / f"{name}.lock"
        path.write_text(lock(*args))
        ids[name] = recipe_id_from_lock(path)
    assert ids["new data"] == ids["base"]
    assert len({ids["base"], ids["new cluster command"], ids["new classifier code"]}) == 3
    base = tmp_path / "base.lock"
    env = {"scikit-learn": "1.7.0", "torch": "2.13.0"}
    same = recipe_id_from_lock(base, environment=env)
    assert same == recipe_id_from_lock(base, environment=dict(env))
    assert same != recipe_id_from_lock(base, environment={**env, "scikit-learn": "1.8.0"})
