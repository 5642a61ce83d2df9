"""A ``--record`` / ``--out`` directory that cannot be made or written is a one-line ``error: ...`` and exit 2
(simulate, compare, run, soak), not a traceback, and nothing is run before it is known."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from deploy.cli import app


def _bad_dirs(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    yield "under a file", f / "run"
    yield "a file", f
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "read-only"
        ro.mkdir()
        ro.chmod(0o555)
        yield "read-only", ro / "run"


COMMANDS = {"simulate": ["simulate", "-q", "-s", "line", "--duration", "0.2"],
            "compare": ["compare", "-s", "line", "--duration", "0.2"],
            "run": ["run", "-s", "line", "--duration", "1"],  # refused before any process starts
            "soak": ["soak", "-s", "loop", "--duration", "5", "--warmup", "1"]}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_unwritable_record_directory_is_one_error_line_and_exit_2(tmp_path, command):
    option = "--out" if command == "compare" else "--record"
    for what, d in _bad_dirs(tmp_path):
        res = CliRunner().invoke(app, [*COMMANDS[command], option, str(d)])
        assert res.exit_code == 2, (what, res.output, res.exception)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {option} {d}: "), (what, res.output)
        assert "Traceback" not in res.output
