"""The guard of the fast tier (root conftest.py): a test that opens a Zenoh session must be marked integration;
unmarked, its ``zenoh.open`` fails with a message that says so, marked, it gets the real one."""

from __future__ import annotations

from pathlib import Path

ROOT_CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"
TESTS = """
import pytest
import zenoh

REAL = zenoh.open

def test_unmarked_opens_a_session():
    zenoh.open(zenoh.Config())

@pytest.mark.integration
def test_marked_gets_the_real_open():
    assert zenoh.open is REAL
"""


def test_an_unmarked_zenoh_session_fails_and_says_to_mark_it(pytester):
    pytester.makeconftest(ROOT_CONFTEST.read_text(encoding="utf-8"))
    pytester.makeini("[pytest]\nmarkers =\n    integration: real processes or Zenoh sessions\n")
    pytester.makepyfile(test_inner=TESTS)
    res = pytester.runpytest("-p", "no:cacheprovider")
    res.assert_outcomes(passed=1, failed=1)
    res.stdout.fnmatch_lines(["*test_unmarked_opens_a_session opens a Zenoh session: mark it "
                              "@pytest.mark.integration*"])
