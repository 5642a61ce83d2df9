from pathlib import Path

import pytest

from common import paths
from common.errors import ScenarioError
from common.obstacles import CircleObstacle
from common.scenario import from_dict, load

SCENARIOS = sorted((Path(__file__).parents[2] / "deploy" / "scenarios").glob("*.toml"))
LINE = {"type": "line", "start": [0.6, 0.0, 0.0], "end": [1.6, 0.0, 0.0]}


def test_shipped_scenarios_load():
    names = {load(p).name for p in SCENARIOS}
    assert {"paper", "line", "deadlock", "wall", "wait", "loop"} <= names


def test_paper_scenario_matches_the_experiment():
    sc = load(next(p for p in SCENARIOS if p.stem == "paper"))
    assert isinstance(sc.path, paths.Sine)
    assert 2.5 <= sc.path.length <= 3.5
    assert len(sc.obstacles) == 1 and isinstance(sc.obstacles[0], CircleObstacle)
    P, R = sc.params.paper, sc.params.rates
    assert (P.R_L, P.R_U, R.odom_hz, R.base_hz, R.cart_hz, R.pid_hz) == (0.3, 0.6, 5.0, 2.0, 65.0, 1000.0)


def test_defaults_come_from_params():
    sc = from_dict({"path": LINE})
    assert sc.params.paper.R_LG == 0.56 and sc.seed == 0 and sc.obstacles == ()
    sc = from_dict({"path": LINE, "paper": {"V_max": 0.3}, "arm": {"gravity_ff": True}})
    assert sc.params.paper.V_max == 0.3 and sc.params.arm.gravity_ff


def test_a_retired_key_of_an_older_run_directory_is_accepted_and_ignored():
    """PlantParams.brake_gain was never read and is gone; a run directory saved before keeps loading."""
    old = from_dict({"path": LINE, "plant": {"brake_gain": 2000.0, "base_radius": 0.25}})
    assert old == from_dict({"path": LINE, "plant": {"base_radius": 0.25}})
    with pytest.raises(ScenarioError, match="unknown key"):
        from_dict({"path": LINE, "arm": {"brake_gain": 2000.0}})


def test_the_reach_check_takes_the_arm_mount_into_account():
    """The start's reach is measured from r_b (the joint-1 axis), not the base centre: an arm mounted 0.4 m
    ahead of the base reaches a path start 1.15 m ahead, which a centred arm cannot."""
    far = {"path": {"type": "line", "start": [1.15, 0.0, 0.0], "end": [2.0, 0.0, 0.0]}}
    with pytest.raises(ScenarioError, match="out of the arm's reach"):
        from_dict(far)
    assert from_dict({**far, "plant": {"mount_xy": [0.4, 0.0]}}).params.plant.mount_xy == (0.4, 0.0)


@pytest.mark.parametrize("d, field, rule", [
    ({"path": LINE, "colour": "red"}, "colour", "unknown key"),
    ({"path": {**LINE, "speed": 1}}, "path.speed", "unknown key"),
    ({"path": LINE, "paper": {"Rmin": 0.3}}, "paper.Rmin", "unknown key"),
    ({"path": LINE, "seed": "one"}, "seed", "integer"),
    ({"path": LINE, "duration": True}, "duration", "number"),
    ({"path": LINE, "duration": -1.0}, "duration", "> 0"),
    ({"path": {**LINE, "end": [1.0, 0.0]}}, "path.end", "3 values"),
    ({"path": {"type": "spiral"}}, "path.type", "one of"),
    ({}, "path", "required"),
    ({"path": LINE, "rates": {"pid_hz": -5.0}}, "rates", "pid_hz"),
    ({"path": LINE, "paper": {"R_min": 0.5}}, "paper", "R_min < R_LA"),
    ({"path": {"type": "line", "start": [0.6, 0.0, 0.35], "end": [1.6, 0.0, 0.35]}}, "path", "height restriction"),
    ({"path": LINE, "obstacles": [{"type": "circle", "centre": [2.0, 1.0], "radius": 0.1},
                                  {"type": "circle", "centre": [2.5, 1.0], "radius": 0.1}]},
     "obstacles[1]", "overlaps"),
    ({"path": LINE, "obstacles": [{"type": "circle", "centre": [0.1, 0.0], "radius": 0.1}]},
     "start.base", "overlaps obstacles[0]"),
    ({"path": LINE, "obstacles": {"type": "circle"}}, "obstacles", "array of tables"),
    ({"path": LINE, "obstacles": [{"type": "circle", "centre": [3.0, 3.0], "radius": -1.0}]}, "obstacles[0]",
     "radius"),
    ({"path": {"type": "line", "start": [1.5, 0.0, 0.0], "end": [2.0, 0.0, 0.0]}}, "start", "out of the arm's reach"),
    ({"path": {"type": "line", "start": [0.3, 0.0, 0.0], "end": [2.0, 0.0, 0.0]}}, "start", "R_min"),
    ({"path": LINE, "start": {"base": [0.0, 0.0]}}, "start.base", "3 values"),
    ({"path": LINE, "start": {"q": [0.0] * 5}}, "start.q", "6 values"),
    ({"path": LINE, "world": {"walls": []}}, "world.walls", "unknown key"),
    ({"path": LINE, "world": []}, "world", "table"),
    ({"path": LINE, "world": {"start_error": [0.1, 0.0]}}, "world.start_error", "3 values"),
    ({"path": LINE, "world": {"start_error": [0.1, "x", 0.0]}}, "world.start_error[1]", "number"),
    ({"path": LINE, "world": {"start_error": [2.0, 0.0, 0.0]}}, "world.start_error", "at most"),
    ({"path": LINE, "world": {"obstacles": {"type": "circle"}}}, "world.obstacles", "array of tables"),
    ({"path": LINE, "world": {"obstacles": [{"type": "post"}]}}, "world.obstacles[0].type", "one of"),
    ({"path": LINE, "world": {"obstacles": [{"type": "circle", "centre": [0.1, 0.0], "radius": 0.1}]}},
     "start.base", "overlaps world.obstacles[0]"),
    ({"path": LINE, "plant": {"laser_dropout": 1.5}}, "plant", "laser_dropout"),
    ({"path": LINE, "plant": {"laser_dropout": 0.6, "laser_spurious": 0.6}}, "plant", "at most 1"),
    ({"path": LINE, "plant": {"odom_noise_v": [0.01, 0.01]}}, "plant.odom_noise_v", "3 values"),
    ({"path": LINE, "plant": {"odom_slip_rate": -1.0}}, "plant", "odom_slip_rate"),
    ({"path": LINE, "plant": {"odom_scale_xy": [0.0, 0.7]}}, "plant", "odom_scale_xy"),
])
def test_bad_scenarios_name_the_field_and_rule(d, field, rule):
    with pytest.raises(ScenarioError) as e:
        from_dict(d)
    assert e.value.field == field
    assert rule in e.value.rule


def test_bad_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("path = [")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(bad)
    ok = tmp_path / "mine.toml"
    ok.write_text('[path]\ntype = "line"\nstart = [0.6, 0.0, 0.0]\nend = [1.0, 0.0, 0.0]\n')
    assert load(ok).name == "mine"


def test_the_world_defaults_to_the_map_and_may_differ_from_it():
    post = {"type": "circle", "centre": [2.0, 1.0], "radius": 0.1}
    sc = from_dict({"path": LINE, "obstacles": [post]})
    assert sc.world == sc.obstacles and sc.start_error == (0.0, 0.0, 0.0) and sc.odom_start == sc.base_start
    # the world may hold obstacles closer than the map's field rule allows (an unmapped post beside a landmark)
    beside = {**post, "centre": [2.3, 1.0]}
    sc = from_dict({"path": LINE, "obstacles": [post], "start": {"base": [0.1, 0.2, 0.3]},
                    "world": {"obstacles": [post, beside], "start_error": [0.2, -0.1, 0.05]}})
    assert len(sc.obstacles) == 1 and len(sc.world) == 2
    assert sc.world[1] == CircleObstacle((2.3, 1.0), 0.1)
    assert sc.odom_start == pytest.approx((0.3, 0.1, 0.35))
    # an empty world: nothing for the laser, while the map keeps its landmark
    assert from_dict({"path": LINE, "obstacles": [post], "world": {"obstacles": []}}).world == ()


def test_the_world_survives_a_run_directorys_round_trip():
    from deploy.telemetry.recording import scenario_to_dict

    post = {"type": "circle", "centre": [2.0, 1.0], "radius": 0.1}
    plant = {"laser_dropout": 0.1, "odom_noise_v": [0.01, 0.0, 0.0]}
    sc = from_dict({"path": LINE, "obstacles": [post], "plant": plant,
                    "world": {"obstacles": [{**post, "centre": [2.03, 1.0]}], "start_error": [0.2, 0.0, 0.1]}})
    assert from_dict(scenario_to_dict(sc), name=sc.name) == sc
    plain = from_dict({"path": LINE, "obstacles": [post]})
    assert from_dict(scenario_to_dict(plain), name=plain.name) == plain
