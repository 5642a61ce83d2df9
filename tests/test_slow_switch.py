"""The one switch for the long variants (the ``slow`` marker): ``--runslow``, or ``REMANIP_LONG=1``, both defined
by the root conftest.py; without either a slow test is skipped, with the reason."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT_CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"
TESTS = """
import pytest

@pytest.mark.slow
def test_long():
    pass

def test_short():
    pass
"""


@pytest.fixture
def inner(pytester, monkeypatch):
    """A pytest run in a directory of its own, with the project's root conftest and a slow and a quick test."""
    monkeypatch.delenv("REMANIP_LONG", raising=False)
    assert ROOT_CONFTEST.is_file(), "no root conftest.py defines the switch"
    pytester.makeconftest(ROOT_CONFTEST.read_text(encoding="utf-8"))
    pytester.makepyfile(test_inner=TESTS)
    return pytester


def test_slow_tests_are_skipped_by_default_with_the_switch_named(inner):
    res = inner.runpytest("-rs")
    res.assert_outcomes(passed=1, skipped=1)
    res.stdout.fnmatch_lines(["*--runslow*REMANIP_LONG=1*"])


@pytest.mark.parametrize("how", ["option", "environment"])
def test_either_switch_runs_them(inner, monkeypatch, how):
    if how == "environment":
        monkeypatch.setenv("REMANIP_LONG", "1")
    res = inner.runpytest(*(["--runslow"] if how == "option" else []))
    res.assert_outcomes(passed=2)
