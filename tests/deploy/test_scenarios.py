"""Scenario names (deploy/scenarios): a shipped name is the shipped scenario whatever the working directory
holds; an argument that looks like a path (a slash, or ending .toml) is a file."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from common.errors import ScenarioError
from deploy.cli import app
from deploy.scenarios import DIR, resolve

#: a valid scenario of its own, to tell it from the shipped one of the same name
MINE = re.sub(r'(?m)^description = .*$', 'description = "mine, not the shipped one"',
              (DIR / "line.toml").read_text(encoding="utf-8"))


def test_a_directory_named_like_a_shipped_scenario_does_not_shadow_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    assert resolve("paper").description == resolve(str(DIR / "paper.toml")).description
    # nor does a file of that name: "paper" is the shipped name; "./paper" is the file
    (tmp_path / "line").write_text(MINE, encoding="utf-8")
    assert resolve("line").description != "mine, not the shipped one"
    assert resolve("./line").description == "mine, not the shipped one"


def test_an_argument_that_looks_like_a_path_is_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    with pytest.raises(ScenarioError, match="cannot read"):
        resolve("./paper")  # the directory: not a scenario file
    (tmp_path / "mine.toml").write_text(MINE, encoding="utf-8")
    assert resolve("mine.toml").description == "mine, not the shipped one"
    (tmp_path / "mine").write_text(MINE, encoding="utf-8")  # not a shipped name: the file
    assert resolve("mine").description == "mine, not the shipped one"
    with pytest.raises(ScenarioError, match="no shipped scenario 'nope'"):
        resolve("nope")


def test_simulate_takes_the_shipped_scenario_beside_a_directory_of_its_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    res = CliRunner().invoke(app, ["simulate", "-s", "paper", "--duration", "0.2", "-q"])
    assert res.exit_code in (0, 1), res.output  # 1: the path is not completed in 0.2 s
    assert res.output.startswith("paper (seed 1): path NOT completed (s reached "), res.output
    assert "the run ended at t = 0.20 s" in res.output
