"""`remanip --help` at a terminal's width: every command's line whole (click cuts a short help it makes itself)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from deploy.cli import SHORT_HELP, app, first_sentence

WIDTH = 80


def _help(*args: str) -> str:
    r = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": str(WIDTH)}, terminal_width=WIDTH)
    assert r.exit_code == 0, r.output
    return r.output


def _commands(text: str) -> dict[str, str]:
    """name -> its (unwrapped) line in the Commands list of a help text."""
    out: dict[str, str] = {}
    name = None
    for line in text.split("Commands:", 1)[1].splitlines():
        if line.startswith("  ") and not line.startswith("   "):
            name, _, rest = line.strip().partition(" ")
            out[name] = rest.strip()
        elif line.strip() and name:
            out[name] += " " + line.strip()
    return out


@pytest.mark.parametrize("group", ["", "topic", "fault"])
def test_no_command_line_is_cut_and_none_is_wider_than_the_terminal(group):
    text = _help(*([group] if group else []))
    assert all(len(line) <= WIDTH for line in text.splitlines()), text
    lines = _commands(text)
    assert len(lines) >= 3, text
    for name, line in lines.items():
        assert not line.endswith("..."), f"{name}: {line}"
        assert line.endswith((".", ")")), f"{name}: cut? {line}"


def test_top_level_lines_are_the_short_texts_or_the_first_sentence():
    lines = _commands(_help())
    assert lines["simulate"] == ("Run a scenario in one process on a virtual clock (deterministic, faster than "
                                 "real time).")
    assert lines["run"] == SHORT_HELP["run"] and lines["top"] == SHORT_HELP["top"]
    assert set(SHORT_HELP) <= set(lines), "a short text for a command that is not there"


def test_first_sentence_keeps_abbreviations():
    assert first_sentence("Show it (e.g. base/cmd_vel). More.") == "Show it (e.g. base/cmd_vel)."
    assert first_sentence("One line\n  over two.") == "One line over two."
