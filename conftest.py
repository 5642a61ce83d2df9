"""The project's one switch for the long variants: tests marked ``slow`` run with ``--runslow`` or with
``REMANIP_LONG=1`` in the environment (the same switch; a test reads it as ``config.getoption("--runslow")``),
and are skipped, saying so, otherwise.

And the guard of the fast tier (``-m "not integration and not long_sim"``, README.md): a test that opens a Zenoh
session without the ``integration`` mark fails, saying to mark it, so the fast tier never opens one."""

from __future__ import annotations

import os

import pytest

LONG_ENV = "REMANIP_LONG"  #: ``REMANIP_LONG=1`` is ``--runslow``


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--runslow", action="store_true", default=False,
                     help=f"run the long variants (tests marked slow); {LONG_ENV}=1 does the same")


def pytest_configure(config: pytest.Config) -> None:
    if os.environ.get(LONG_ENV) == "1":
        config.option.runslow = True


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason=f"long variant: run with --runslow or {LONG_ENV}=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _zenoh_sessions_are_integration(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Outside tests marked ``integration``, ``zenoh.open`` raises (the test, not the code, is then wrong)."""
    if "integration" in request.keywords:
        return
    import zenoh

    def refuse(*args, **kwargs):
        raise RuntimeError(f"{request.node.nodeid} opens a Zenoh session: mark it @pytest.mark.integration")

    monkeypatch.setattr(zenoh, "open", refuse)
