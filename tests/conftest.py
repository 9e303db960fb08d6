"""Shared fixtures: the public data folder, isolated stores per test session."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from prlp.paths import shared_data_dir

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")
# Every Prefect of the session (in-process flows, CLI subprocesses) gets a throwaway home, never
# the user's ~/.prefect; the flow harness and the server tests set their own on top.
os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="prlp-prefect-home-"))

# Property tests are derandomized by default (CI and `make test` alike): the same examples every
# run, so a failure replays anywhere and the suite cannot flake. `HYPOTHESIS_PROFILE=explore`
# draws fresh random examples (and keeps them in the local example database) when hunting bugs.
# Registered over Hypothesis's own "ci" profile, so its no-deadline and no-"too slow" settings are
# restated: no property test asserts a wall time (a loaded 2-core runner would flake).
settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    print_blob=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The public datasets folder (``$PRLP_SHARED_DATA``); skips the test where it is absent."""
    path = shared_data_dir()
    if not (path / "README.md").exists():
        pytest.skip(f"public datasets not found at {path} (set PRLP_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def prefect_harness(tmp_path_factory: pytest.TempPathFactory):
    """One ephemeral Prefect API server for every in-process flow of the session.

    Its own ``PREFECT_HOME`` (cached results persist there across sessions) and
    ``prefect_test_harness(server_startup_timeout=600)``; a server start costs 8-18 s on an idle
    machine (far more on a loaded 2-core one: the demo allows 600 s too), so the flow tests
    (``tests/test_flows.py``) and the fault tests share this one.
    """
    from prefect.settings import PREFECT_HOME, temporary_settings
    from prefect.testing.utilities import prefect_test_harness

    home = tmp_path_factory.mktemp("prefect-home")
    with (
        temporary_settings(updates={PREFECT_HOME: str(home)}),
        prefect_test_harness(server_startup_timeout=600),
    ):
        _first_flow_run()
        yield


def _first_flow_run() -> None:
    """Run one trivial flow, so that Prefect's console log handler binds to the real stderr.

    Otherwise a first flow run inside ``typer.testing.CliRunner`` binds it to the runner's
    stream, which is closed afterwards: every later flow's log line then fails (RecursionError).
    """
    from prefect import flow, get_run_logger

    @flow(name="harness-warm-up")
    def warm_up() -> None:
        get_run_logger().info("harness ready")

    warm_up()


def shared_subdir(shared: Path, name: str) -> Path:
    """A dataset folder under the shared data, skipping the test when it is missing."""
    path = shared / name
    if not path.exists():
        pytest.skip(f"{name} not found under {shared}")
    return path


def _require_all_tests() -> bool:
    """Whether every test must run (``PRLP_REQUIRE_ALL_TESTS=1``, set by ``.ci/run``)."""
    return os.environ.get("PRLP_REQUIRE_ALL_TESTS") == "1"


def _fail_skip(report: pytest.CollectReport | pytest.TestReport, what: str) -> None:
    """Turn a skip report into a failure that keeps the skip's reason."""
    reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else report.longrepr
    report.outcome = "failed"
    report.longrepr = (
        f"{what} skipped where every test must run (PRLP_REQUIRE_ALL_TESTS=1): {reason}"
    )


@pytest.hookimpl(tryfirst=True)
def pytest_collectreport(report: pytest.CollectReport) -> None:
    """Under ``PRLP_REQUIRE_ALL_TESTS=1`` a module skipped while collected fails too.

    A module-level ``pytest.skip``/``importorskip`` never reaches :func:`pytest_runtest_makereport`
    (its tests are never collected), so without this a whole module could vanish from CI.
    """
    if _require_all_tests() and report.skipped:
        _fail_skip(report, "module")
        _SKIPPED_MODULES.append(report.nodeid)


_SKIPPED_MODULES: list[str] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """A module skipped at collection under ``PRLP_REQUIRE_ALL_TESTS=1`` fails the run."""
    if _SKIPPED_MODULES and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):
    """Under ``PRLP_REQUIRE_ALL_TESTS=1`` (set by ``.ci/run``) a skipped test fails instead.

    CI installs every tool the suite needs, so a skip there means a test that never ran.
    """
    outcome = yield
    report = outcome.get_result()
    if _require_all_tests() and report.skipped and not hasattr(report, "wasxfail"):
        _fail_skip(report, "test")
