"""Services unreachable or failing mid-run: bounded retries, then one clear error; the gate never
promotes on incomplete metrics.

MLflow: a tracking URI where nothing listens (unreachable from the start), and a real sqlite
store whose client starts failing with connection errors in the middle of a registration.
Prefect: the ingest flow started against an API URL where nothing listens.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from prlp.config import GateParams, MlflowParams, Params
from prlp.registry.client import RegistryUnavailableError
from prlp.registry.gate import GateMetrics, decide

REPO = Path(__file__).resolve().parents[2]


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again when the block ends: nothing listens


@pytest.fixture
def no_env_uri(monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)


def test_mlflow_unreachable_gives_bounded_retries_then_one_clear_error(
    no_env_uri, registry_setup, tmp_path, monkeypatch
):
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    _, predictor, good, _, _ = registry_setup
    url = f"http://127.0.0.1:{closed_port()}"
    monkeypatch.setenv("PRLP_HOME", str(tmp_path / "home"))
    params = Params(mlflow=MlflowParams(tracking_uri=url, retries=2, backoff_s=0.05))
    with pytest.raises(RegistryUnavailableError) as info:
        log_retrain(params, good, repo=REPO)
    message = str(info.value)
    assert url in message and "after 3 attempt(s)" in message
    assert "\n" not in message
    with pytest.raises(RegistryUnavailableError, match="unreachable"):
        register_and_gate("0" * 32, predictor, good, params)


def test_cli_reports_an_unreachable_mlflow_as_one_line(registry_setup, tmp_path):
    _, _, good, _, _ = registry_setup
    url = f"http://127.0.0.1:{closed_port()}"
    (tmp_path / "params.yaml").write_text(
        f"mlflow:\n  tracking_uri: {url}\n  retries: 1\n  backoff_s: 0.05\n"
    )
    env = {**os.environ, "PRLP_HOME": str(tmp_path / "home")}
    env.pop("MLFLOW_TRACKING_URI", None)
    proc = subprocess.run(
        [sys.executable, "-m", "prlp.cli", "registry", "log", "--metrics-dir", str(good),
         "--params", str(tmp_path / "params.yaml")],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"prlp: error: MLflow tracking server {url} unreachable" in proc.stderr + proc.stdout


class FlakyClient:
    """Wraps a real MlflowClient; ``method`` raises ConnectionError from its n-th call on."""

    def __init__(self, client, method: str, after: int, recover_after: int | None = None):
        self._client, self._method, self._after = client, method, after
        self._recover = recover_after
        self.calls = 0

    def __getattr__(self, name):
        attr = getattr(self._client, name)
        if name != self._method:
            return attr

        def flaky(*args, **kwargs):
            self.calls += 1
            broken = self.calls >= self._after and (
                self._recover is None or self.calls < self._recover
            )
            if broken:
                raise ConnectionError(f"connection refused (injected, call {self.calls})")
            return attr(*args, **kwargs)

        return flaky


def _registry(uri: str):
    from mlflow import MlflowClient

    from prlp.registry.models import MODEL_NAMES

    client = MlflowClient(tracking_uri=uri, registry_uri=uri)
    out = {}
    for name in MODEL_NAMES:
        out[name] = {
            str(v.version): dict(v.tags) for v in client.search_model_versions(f"name='{name}'")
        }
    return client, out


def test_mlflow_failing_mid_registration_leaves_no_half_model_and_no_champion_change(
    no_env_uri, registry_setup, tmp_path, monkeypatch
):
    from prlp.registry.client import make_client
    from prlp.registry.models import RISK
    from prlp.registry.promotion import CHAMPION, version_by_alias
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    _, predictor, good, better, _ = registry_setup
    monkeypatch.setenv("PRLP_HOME", str(tmp_path / "home"))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    params = Params(mlflow=MlflowParams(tracking_uri=uri, retries=2, backoff_s=0.01))
    first = register_and_gate(log_retrain(params, good, repo=REPO).run_id, predictor, good, params)
    assert first.promote
    # the server goes away after the first version of the next bundle was created
    flaky = FlakyClient(make_client(params.mlflow), "create_model_version", after=2)
    run = log_retrain(params, better, repo=REPO)
    with pytest.raises(RegistryUnavailableError, match="after 3 attempt"):
        register_and_gate(run.run_id, predictor, better, params, client=flaky)
    assert flaky.calls == 1 + 3  # one good call, then the bounded retries
    client, versions = _registry(uri)
    assert str(version_by_alias(client, RISK, CHAMPION).version) == str(first.version)
    registered = [
        (n, v) for n, vs in versions.items() for v, t in vs.items()
        if t.get("prlp.status") == "registered"
    ]  # fmt: skip
    assert sorted(registered) == sorted(
        (n, v)
        for n, vs in versions.items()
        for v in vs
        if versions[n][v].get("prlp.bundle") == versions[RISK][str(first.version)]["prlp.bundle"]
    )
    # a blip (two failures, then the server answers) is absorbed by the retries
    blip = FlakyClient(make_client(params.mlflow), "create_model_version", 1, recover_after=3)
    run = log_retrain(params, better, repo=REPO)
    decision = register_and_gate(run.run_id, predictor, better, params, client=blip)
    assert decision.promote and blip.calls == 4
    assert str(version_by_alias(client, RISK, CHAMPION).version) == str(decision.version)


def test_gate_with_missing_alert_metric_never_promotes_end_to_end(
    no_env_uri, registry_setup, tmp_path, monkeypatch
):
    from prlp.registry.models import RISK
    from prlp.registry.promotion import CHAMPION, version_by_alias
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    _, predictor, good, _, _ = registry_setup
    monkeypatch.setenv("PRLP_HOME", str(tmp_path / "home"))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    params = Params(mlflow=MlflowParams(tracking_uri=uri, retries=1, backoff_s=0.01))
    risk = json.loads((good / "risk.json").read_text())
    del risk["kitti"]["error"]["Alert"]
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "risk.json").write_text(json.dumps(risk))
    decision = register_and_gate(
        log_retrain(params, partial, repo=REPO).run_id, predictor, partial, params
    )
    assert not decision.promote and "incomplete metrics" in decision.reason
    assert "alert_error" in decision.reason
    client, _ = _registry(uri)
    assert version_by_alias(client, RISK, CHAMPION) is None


value = st.one_of(
    st.floats(0, 0.04),
    st.just(math.nan),
    st.just(math.inf),
    st.none(),
    st.just("n/a"),
    st.just("0.01"),
    st.just(True),
    st.just([0.01]),
)
CHAMPION = {"kitti": {"accuracy": 0.5, "error": {"Dangerous": 0.04, "Alert": 0.14}}}


def _number(v) -> bool:
    return isinstance(v, float | int) and not isinstance(v, bool) and math.isfinite(v)


def _expected_promotion(risk, champion, gate: GateParams) -> bool:
    """The gate's rule for complete metrics, restated independently of prlp.registry.gate."""
    for block in risk.values():
        acc, err = block["accuracy"], block["error"]
        if not (0 <= acc <= 1 and 0 <= err["Dangerous"] <= 1 and 0 <= err["Alert"] <= 1):
            return False
        if not (
            err["Dangerous"] < gate.max_dangerous_error and err["Alert"] < gate.max_alert_error
        ):
            return False
        if acc < gate.min_accuracy - 1e-12:
            return False
    if champion is None:
        return True
    for ds, ref in champion.items():
        if ds not in risk:
            return False  # a candidate must cover every dataset the champion covers
        acc, err = risk[ds]["accuracy"], risk[ds]["error"]
        tol, slack = gate.error_tolerance, 1e-12
        if err["Dangerous"] > ref["error"]["Dangerous"] + tol + slack:
            return False
        if err["Alert"] > ref["error"]["Alert"] + tol + slack:
            return False
        if acc < ref["accuracy"] - gate.max_accuracy_drop - slack:
            return False
    return True


@settings(max_examples=300, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["kitti", "vci-dut", "bags"]),
        st.fixed_dictionaries(
            {},
            optional={
                "accuracy": st.one_of(value, st.floats(0.9, 1)),
                "error": st.fixed_dictionaries(
                    {}, optional={"Dangerous": value, "Alert": value, "Jointly Safe": value}
                ),
            },
        ),
        max_size=3,
    ),
    st.booleans(),
)
# The input that made CI fail on a fresh clone: complete metrics, accuracy 0.0, against a
# champion at 0.5 (floor 0.49). The old oracle expected a promotion; the gate rightly refuses.
@example(risk={"kitti": {"accuracy": 0.0, "error": {"Dangerous": 0.0, "Alert": 0.0}}},
         with_champion=True)  # fmt: skip
# Complete and good on a dataset the champion lacks: must not skip the comparison.
@example(risk={"bags": {"accuracy": 0.95, "error": {"Dangerous": 0.0, "Alert": 0.0}}},
         with_champion=True)  # fmt: skip
def test_gate_never_promotes_on_incomplete_metrics(risk, with_champion):
    cand = GateMetrics.from_risk_metrics(
        risk, clustering={ds: {"naming": {"ok": True}} for ds in risk}
    )
    champ = GateMetrics.from_risk_metrics(CHAMPION) if with_champion else None

    def complete(block) -> bool:
        err = block.get("error", {})
        return all(
            _number(v) for v in (block.get("accuracy"), err.get("Dangerous"), err.get("Alert"))
        )

    gate = GateParams()
    decision = decide(cand, champ, gate)
    if not risk or not all(complete(b) for b in risk.values()):
        assert not decision.promote
        assert "incomplete metrics" in decision.reason
    else:
        expected = _expected_promotion(risk, CHAMPION if with_champion else None, gate)
        assert decision.promote is expected, decision.reason


def test_prefect_api_unreachable_fails_the_ingest_clearly_and_in_bounded_time(tmp_path):
    url = f"http://127.0.0.1:{closed_port()}/api"
    (tmp_path / "data" / "landing").mkdir(parents=True)
    env = {
        **os.environ,
        "PREFECT_API_URL": url,
        "PREFECT_CLIENT_MAX_RETRIES": "2",
        "PREFECT_HOME": str(tmp_path / "prefect-home"),
    }
    proc = subprocess.run(
        [sys.executable, "-m", "prlp.cli", "flow", "ingest", "-C", str(tmp_path)],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=240,
    )  # fmt: skip
    output = proc.stdout + proc.stderr
    assert proc.returncode != 0, output
    assert "Traceback" not in output, output[-3000:]
    assert "prlp: error" in output and url.rstrip("/") in output, output[-2000:]
    assert len([ln for ln in output.splitlines() if "prlp: error" in ln]) == 1
    assert not (tmp_path / "data" / "raw").exists()


def test_gate_lock_left_by_a_killed_local_process_is_taken_over_at_once(
    no_env_uri, tmp_path, monkeypatch
):
    """A retrain SIGKILLed inside the gate must not block the next one for ``lock_ttl_s``."""
    from prlp.registry.client import make_client
    from prlp.registry.lock import LOCK_MODEL, GateLockTimeoutError, RegistryLock

    monkeypatch.setenv("PRLP_HOME", str(tmp_path / "home"))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    # a 2 s wait against a 600 s TTL: acquiring succeeds only by taking the dead owner's lock over
    params = MlflowParams(tracking_uri=uri, retries=0, lock_timeout_s=2, lock_ttl_s=600)
    client = make_client(params)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    later = f"{time.time() + 600:.3f}"
    client.create_registered_model(
        LOCK_MODEL, tags={"owner": f"{socket.gethostname()}:{dead.pid}:x", "expires_at": later}
    )
    with RegistryLock(client, params) as lock:
        assert client.get_registered_model(LOCK_MODEL).tags["owner"] == lock.token
    # a live holder is respected until the timeout
    client.create_registered_model(
        LOCK_MODEL, tags={"owner": f"{socket.gethostname()}:{os.getpid()}:y", "expires_at": later}
    )
    short = MlflowParams(tracking_uri=uri, retries=0, lock_timeout_s=0.5, lock_ttl_s=600)
    with pytest.raises(GateLockTimeoutError, match="still held by"):
        RegistryLock(client, short).acquire()


@pytest.fixture
def silent_server():
    """A port that accepts TCP connections (kernel backlog) but never answers a byte."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(64)
        yield f"http://127.0.0.1:{s.getsockname()[1]}"


def test_a_server_that_accepts_but_never_answers_fails_fast_with_one_clear_line(
    silent_server, tmp_path
):
    """It took 249 s (request timeouts x HTTP retries x our retries); the /health probe fails
    at its first unanswered request, whatever the retry policy (measured in
    benchmarks/bench_registry.py)."""
    (tmp_path / "params.yaml").write_text(
        f"mlflow:\n  tracking_uri: {silent_server}\n  retries: 3\n  backoff_s: 1.0\n"
        "  probe_timeout_s: 2.0\n"
    )
    env = {**os.environ, "PRLP_HOME": str(tmp_path / "home")}
    env.pop("MLFLOW_TRACKING_URI", None)
    champion = "models:/prlp-risk@champion"
    for args in (["registry", "show"], ["predict", str(tmp_path), "-m", champion]):
        proc = subprocess.run(
            [sys.executable, "-m", "prlp.cli", *args, "--params", str(tmp_path / "params.yaml")],
            capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120,
        )  # fmt: skip
        assert proc.returncode == 1, proc.stdout + proc.stderr
        assert "Traceback" not in proc.stderr
        assert (
            f"prlp: error: MLflow tracking server {silent_server} unreachable: it accepts "
            "connections but did not answer /health within 2 s" in proc.stderr
        ), proc.stderr


def test_mlflow_requests_get_the_configured_timeout(monkeypatch):
    from prlp.registry.client import configure_environment

    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "unset")  # records the original value
    monkeypatch.delenv("MLFLOW_HTTP_REQUEST_TIMEOUT")  # ... so undo restores it
    configure_environment(MlflowParams(request_timeout_s=7.5))
    assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "8"
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "99")  # the user's value wins
    configure_environment(MlflowParams(request_timeout_s=7.5))
    assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "99"
