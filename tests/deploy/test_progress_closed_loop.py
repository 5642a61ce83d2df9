"""Closed loop, in-process (virtual clock): the path keeps advancing (issue 19).

The long-run deadlock: a reference that sweeps round the base winds joint 1 into a limit and ends up across the
sector joint 1 cannot cross; the paper's translation-only base stands still (reference in its dead zone) and the
IK fails for ever. These runs use the very nodes of ``remanip run`` (deploy.simulate) and judge them with the
soak's progress check (deploy.report.progress).

Every shipped scenario runs for 3x its duration (a path that does not repeat ends when done); a repeating one, by
default, for three laps' worth (3 arc lengths at v_ref, with 30 % slack), and for 3x its duration with
REMANIP_LONG=1 (or --runslow where a conftest defines it): ``loop`` is 600 s, 1800 s in-process is minutes.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from deploy.scenarios import names, resolve
from deploy.simulate import simulate

pytestmark = [pytest.mark.timeout(900), pytest.mark.long_sim]  # scenarios run 3x over, in-process


def _long(config: pytest.Config) -> bool:
    try:
        slow = bool(config.getoption("--runslow"))
    except ValueError:  # no conftest defines the option
        slow = False
    return os.environ.get("REMANIP_LONG") == "1" or slow


def _heading(sc, on: bool):
    return sc.with_params(base=dataclasses.replace(sc.params.base, heading_control=on))


def test_the_reference_behind_the_base_is_brought_round_and_the_laps_complete():
    """``behind``: the loop rectangle with the base started facing away (joint 1 at 157.7 of 160 deg, the reference
    moving further round). The heading behaviour turns the base; the laps complete, the IK is never blocked for
    long and there is no reseed storm."""
    sc = resolve("behind")
    assert sc.params.base.heading_control  # on by default outside paper.toml
    res = simulate(sc, duration=200.0)
    passed, detail = res.progress.verdict()
    assert passed is True, detail
    assert res.progress.laps >= 2, detail
    arm, base = res.nodes["arm"].counters, res.nodes["base"].counters
    assert base.get("heading", 0) > 0  # the base did turn
    assert arm.get("reseed", 0) <= 2 and arm.get("ik_blocked", 0) <= 2, arm
    assert res.nodes["plant"].world.base.theta != sc.base_start[2]  # it turned (and keeps turning with the path)
    assert res.nodes["arm"].e_norm < 0.05  # the arm's own error, from its theta-rotated frames, agrees
    assert res.progress.e_peak < 0.1  # and so does the true one (r_dg - the plant's r_g), all along


def test_frames_agree_at_a_heading_far_from_zero():
    """theta = -2.5 rad (``behind``'s start): the arm's start pose (IK of the path start in the turned shoulder
    frame), the plant's true gripper, the telemetry's stick figure and the arm's world transform are one point."""
    from common.frames import base_to_world
    from common.puma560 import wrist_centre
    from deploy.factory import initial_q
    from sim_plant.world import PlantWorld

    sc = resolve("behind")
    pp = sc.params.plant
    world = PlantWorld(sc, initial_q(sc))
    tr = world.truth()
    assert tr.base[2] == pytest.approx(-2.5)
    assert np.allclose(tr.r_g, sc.path.p(0.0), atol=1e-9)
    assert np.allclose(base_to_world(wrist_centre(world.arm.q), tr.base, pp.mount_xy, pp.mount_yaw), tr.r_g,
                       atol=1e-9)


def test_without_heading_the_same_start_deadlocks_and_the_arm_says_ik_blocked_without_a_reseed_storm():
    """The paper's base on the same start: the progress check fails, the arm holds C = 0 (``ik_blocked``) instead of
    reseeding at 5 Hz (seen: 441 reseeds)."""
    res = simulate(_heading(resolve("behind"), False), duration=80.0)
    passed, detail = res.progress.verdict()
    assert passed is False and "stood still" in detail, detail
    arm = res.nodes["arm"].counters
    assert arm.get("ik_blocked", 0) >= 1 and arm.get("ik_blocked_steps", 0) > 30 * 65, arm
    assert arm.get("reseed", 0) <= 3, arm
    assert res.nodes["arm"].C == 0.0  # the reference waits
    assert res.nodes["base"].counters.get("heading", 0) == 0


@pytest.mark.parametrize("name", names())
def test_every_shipped_scenario_keeps_making_progress_for_three_times_its_duration(name, request):
    sc = resolve(name)
    if sc.repeat and not _long(request.config):
        t_max = min(3 * sc.duration, 3 * 1.3 * sc.path.arc_length / sc.params.paper.v_ref)
    else:
        t_max = 3 * sc.duration
    res = simulate(sc, duration=t_max)
    passed, detail = res.progress.verdict()
    # a path done before the check's shortest window (30 s: `wait` with the tracking controller) leaves the
    # progress check with too little to judge; completion itself is then the proof that it never stalled
    assert passed is True or (passed is None and res.completed and not sc.repeat), f"{name}: {detail}"
    if sc.repeat:
        assert res.progress.laps >= min(3, int(t_max * sc.params.paper.v_ref / sc.path.arc_length / 1.3)), detail
    else:
        assert res.completed, f"{name}: path not completed within {t_max:g} s ({detail})"
