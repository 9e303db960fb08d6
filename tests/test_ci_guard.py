"""The CI contract on skips: under ``PRLP_REQUIRE_ALL_TESTS=1`` nothing may skip, not even a module.

Runs the suite's own ``conftest.py`` in a scratch pytest session (``pytester``) on a module skipped
while collected, a test that skips and a test that passes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).with_name("conftest.py").read_text(encoding="utf-8")


def _session(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(
        test_module_skip='import pytest\npytest.importorskip("no_such_module_prlp")\n'
        "def test_never():\n    pass\n",
        test_inside='import pytest\ndef test_skips():\n    pytest.skip("tool missing")\n'
        "def test_runs():\n    pass\n",
    )


def test_strict_mode_fails_module_and_test_skips(pytester: pytest.Pytester, monkeypatch) -> None:
    _session(pytester)
    monkeypatch.setenv("PRLP_REQUIRE_ALL_TESTS", "1")
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    outcomes = result.parseoutcomes()
    assert outcomes.get("passed") == 1 and "skipped" not in outcomes
    assert outcomes.get("failed") == 1 and outcomes.get("errors", outcomes.get("error")) == 1
    result.stdout.fnmatch_lines(["*module skipped where every test must run*no_such_module_prlp*"])


def test_without_strict_mode_skips_stay_skips(pytester: pytest.Pytester, monkeypatch) -> None:
    _session(pytester)
    monkeypatch.delenv("PRLP_REQUIRE_ALL_TESTS", raising=False)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.OK
    assert result.parseoutcomes() == {"passed": 1, "skipped": 2}
