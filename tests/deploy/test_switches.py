"""The arm controller's switches (issue 13): one ArmNode, [arm] options in the scenario, flags on the commands."""

from __future__ import annotations

import dataclasses

import pytest
from typer.testing import CliRunner

from common.params import ArmParams
from common.scenario import load
from deploy.cli import app, switches
from deploy.scenarios import names, resolve
from deploy.soak.runner import scenario_file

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


def test_a_changed_scenario_goes_to_the_children_as_a_file(tmp_path):
    """`remanip run` with a switch hands its children the scenario file with the overrides: the same scenario."""
    flags = dict(joint_ff=False, compensation=False, feedforward=None, odom_blend=0.1)
    assert switches.overrides(**flags) == {"arm": {"joint_ff": False, "odometry_compensation": False,
                                                   "odom_blend_s": 0.1}}
    assert switches.overrides(feedforward=None) == {}
    want = switches.apply(resolve("tracking"), **flags)
    f = scenario_file("tracking", switches.overrides(**flags), tmp_path)
    assert load(f) == dataclasses.replace(want, source=str(f))


@pytest.mark.parametrize("command", ["simulate", "run", "compare"])
def test_every_command_has_the_flags_and_refuses_a_bad_value_in_one_line(command):
    r = CliRunner().invoke(app, [command, "--help"], terminal_width=200)
    for flag in ("--compensation", "--feedforward", "--joint-ff", "--odom-blend"):
        assert flag in r.output, f"{command} --help lacks {flag}"
    r = CliRunner().invoke(app, [command, "--odom-blend", "-1", "--duration", "1"])
    assert r.exit_code == 2 and r.output.strip().splitlines()[-1].startswith("error: ArmParams.odom_blend_s")


def test_the_landmarks_flag_switches_the_localisation_in_simulate_and_run(tmp_path):
    """--no-landmarks turns the laser localisation of a scenario off (and --landmarks on), in-process and for the
    children of `remanip run` alike (the file they are handed)."""
    sc = resolve("tracking")
    assert sc.params.localisation.landmarks
    off = switches.apply(sc, landmarks=False)
    assert not off.params.localisation.landmarks
    assert dataclasses.replace(off.params.localisation, landmarks=True) == sc.params.localisation
    assert switches.apply(resolve("paper"), landmarks=True).params.localisation.landmarks
    f = scenario_file("tracking", switches.overrides(landmarks=False), tmp_path)
    assert load(f) == dataclasses.replace(off, source=str(f))
    for command in ("simulate", "run"):
        r = CliRunner().invoke(app, [command, "--help"], terminal_width=200)
        assert "--no-landmarks" in r.output, f"{command} --help lacks --landmarks/--no-landmarks"
