"""The arm controller's switches (issue 13): one ArmNode, [arm] options in the scenario, flags on the commands."""

from __future__ import annotations

import dataclasses
import json

import pytest
from typer.testing import CliRunner

from common.params import ArmParams
from deploy.cli import app, switches
from deploy.scenarios import load_json, names, resolve
from deploy.telemetry.recording import scenario_to_dict

IMPROVED = ("odometry_compensation", "feedforward", "joint_ff")


def test_defaults_are_the_improved_controller_everywhere_but_in_paper_mode():
    assert all(getattr(ArmParams(), f) for f in IMPROVED) and ArmParams().odom_blend_s > 0
    for n in names():
        arm = resolve(n).params.arm
        if n == "paper":
            assert not any(getattr(arm, f) for f in IMPROVED), "paper.toml keeps the paper's controller"
        else:
            assert all(getattr(arm, f) for f in IMPROVED), f"{n}: the improved controller is the default"


def test_apply_sets_only_the_given_flags():
    sc = resolve("tracking")
    assert switches.apply(sc) is sc
    off = switches.apply(sc, feedforward=False, joint_ff=None, odom_blend=0.0)
    assert (off.params.arm.feedforward, off.params.arm.joint_ff, off.params.arm.odom_blend_s) == (False, True, 0.0)
    assert dataclasses.replace(off.params.arm, feedforward=True, odom_blend_s=0.2) == sc.params.arm


def test_a_changed_scenario_goes_to_the_children_as_json(tmp_path):
    """`remanip run` with a switch hands its children the changed scenario in a .json file: the same scenario back."""
    sc = switches.apply(resolve("tracking"), joint_ff=False, compensation=False)
    f = tmp_path / "tracking.json"
    f.write_text(json.dumps(scenario_to_dict(sc)))
    back = resolve(str(f))
    assert back == dataclasses.replace(sc, source=str(f))
    assert load_json(f).params.arm.joint_ff is False
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(Exception, match="JSON object"):
        resolve(str(bad))


@pytest.mark.parametrize("command", ["simulate", "run", "compare"])
def test_every_command_has_the_flags_and_refuses_a_bad_value_in_one_line(command):
    r = CliRunner().invoke(app, [command, "--help"], terminal_width=200)
    for flag in ("--compensation", "--feedforward", "--joint-ff", "--odom-blend"):
        assert flag in r.output, f"{command} --help lacks {flag}"
    r = CliRunner().invoke(app, [command, "--odom-blend", "-1", "--duration", "1"])
    assert r.exit_code == 2 and r.output.strip().splitlines()[-1].startswith("error: ArmParams.odom_blend_s")
