"""The runs of a sweep: seeds, --set parsing, the product, and overrides refused by the scenario's own rules."""

from __future__ import annotations

import dataclasses

import pytest

from common.errors import ScenarioError
from deploy.scenarios import names, resolve
from deploy.sweep import plan


def test_seeds_ranges_and_lists():
    assert plan.parse_seeds("1-5") == (1, 2, 3, 4, 5)
    assert plan.parse_seeds("0") == (0,)
    assert plan.parse_seeds("1-3,9, 2 ,12-13") == (1, 2, 3, 9, 12, 13)


@pytest.mark.parametrize("bad", ["", "a", "-1", "5-3", "1-", "1.5"])
def test_bad_seeds_are_refused(bad):
    with pytest.raises(ScenarioError, match="--seeds"):
        plan.parse_seeds(bad)


def test_values_split_outside_brackets_and_quotes():
    assert plan.split_values("true,false") == ["true", "false"]
    assert plan.split_values("[0.1, 0.0, 0.0],[0.2,0,0]") == ["[0.1, 0.0, 0.0]", "[0.2,0,0]"]
    assert plan.split_values('"a,b",c') == ['"a,b"', "c"]
    assert [plan.parse_value(v) for v in ("true", "0.2", "3", "[1, 2]", '"x"', "word")] == \
        [True, 0.2, 3, [1, 2], "x", "word"]


@pytest.mark.parametrize("bad, match", [("arm.feedforward", "KEY=V1"), ("=1", "KEY=V1"), ("seed=1,2", "--seeds"),
                                        ("seed.x=1", "--seeds"),
                                        ("duration=1,", "empty value")])
def test_malformed_set_options(bad, match):
    with pytest.raises(ScenarioError, match=match):
        plan.parse_set(bad)


def test_product_of_seeds_and_overrides_each_applied():
    sc = resolve("paper")
    runs = plan.plan([sc], (1, 2, 3), [plan.parse_set("arm.feedforward=true,false"),
                                       plan.parse_set("duration=5,7.5")])
    assert len(runs) == 12 and len({r.run_id for r in runs}) == 12
    built = [r.build() for r in runs]
    assert [(b.params.arm.feedforward, b.duration, b.seed) for b in built[:4]] == \
        [(True, 5.0, 1), (True, 5.0, 2), (True, 5.0, 3), (True, 7.5, 1)]
    assert {b.params.arm.feedforward for b in built} == {True, False}
    # everything else is the scenario's own
    b = built[0]
    assert b.params.arm == dataclasses.replace(sc.params.arm, feedforward=True)
    assert (b.path, b.obstacles, b.base_start, b.params.plant) == (sc.path, sc.obstacles, sc.base_start,
                                                                   sc.params.plant)
    assert runs[0].run_id == "paper__arm.feedforward=true__duration=5__seed=001"
    assert len({r.variant for r in runs}) == 4


def test_no_override_builds_the_scenario_itself():
    sc = resolve("tracking")
    (run,) = plan.plan([sc], (4,), [])
    assert run.build() == dataclasses.replace(sc, seed=4)


def test_list_values_and_indexed_keys():
    sc = resolve("paper")
    runs = plan.plan([sc], (1,), [plan.parse_set("start.base=[0.0, -0.6, 0.0],[0.05, -0.6, 0.0]"),
                                  plan.parse_set("obstacles.0.radius=0.12")])
    assert [r.build().base_start for r in runs] == [(0.0, -0.6, 0.0), (0.05, -0.6, 0.0)]
    assert runs[0].build().obstacles[0].radius == 0.12
    assert "~" in runs[0].run_id and runs[0].run_id != runs[1].run_id  # brackets and spaces: made safe, kept apart


@pytest.mark.parametrize("option, names", [
    ("arm.feedforwad=true", ["arm.feedforwad", "unknown key", "feedforward"]),
    ("nosuch.key=0.1", ["nosuch", "unknown key", "localisation"]),
    ("arm.feedforward=3", ["arm.feedforward", "must be a bool"]),
    ("paper.R_L=0.7", ["paper"]),  # the parameter class's own rule (R_L < R_U)
    ("duration=-1", ["duration", "> 0"]),
    ("duration.x=1", ["duration", "not a table"]),
    ("obstacles.3.radius=0.1", ["obstacles.3", "index"]),
])
def test_bad_override_is_the_scenarios_own_error(option, names):
    with pytest.raises(ScenarioError) as e:
        plan.plan([resolve("paper")], (1,), [plan.parse_set(option)])
    msg = str(e.value)
    assert "\n" not in msg
    for n in names:
        assert n in msg


def test_a_key_twice_is_refused():
    with pytest.raises(ScenarioError, match="two --set"):
        plan.plan([resolve("paper")], (1,), [plan.parse_set("duration=1"), plan.parse_set("duration=2")])


def test_several_scenarios_are_variants():
    runs = plan.plan([resolve("paper"), resolve("tracking")], (1, 2), [])
    assert [r.run_id for r in runs] == ["paper__seed=001", "paper__seed=002", "tracking__seed=001",
                                        "tracking__seed=002"]
    assert [plan.variant_label(r.variant) for r in runs[::2]] == ["paper", "tracking"]


@pytest.mark.parametrize("name", names())
def test_a_scenario_survives_its_mapping(name):
    """An override is applied to scenario_to_dict's mapping and built again: that mapping must hold every part of
    the scenario (a section added to the file format but not to the mapping would be lost with any --set)."""
    sc = resolve(name)
    (run,) = plan.plan([sc], (sc.seed,), [plan.parse_set(f"duration={sc.duration}")])
    assert run.build() == sc


def test_world_keys_take_overrides_like_any_other():
    """The robustness table (the world is not the map) sweeps [world] start_error: a key like any other."""
    sc = resolve("paper")
    if not hasattr(sc, "start_error"):
        pytest.skip("the scenario format has no [world] start_error yet")
    runs = plan.plan([sc], (1,), [plan.parse_set("world.start_error=[0.0, 0.0, 0.0],[0.05, 0.0, 0.01]")])
    assert [r.build().start_error for r in runs] == [(0.0, 0.0, 0.0), (0.05, 0.0, 0.01)]


# ---------------------------------------------------------------- plans (--plan)

PLAN = """
seeds = "1-2"
table = "variants"
set = ["arm.feedforward=true,false"]

[[variant]]
name = "near"
scenario = "paper"
[variant.set]
"world.obstacles" = [{ type = "circle", centre = [1.23, -0.15], radius = 0.1 }]
world.start_error = [0.05, 0.0, 0.01]

[[variant]]
name = "plain"
scenario = "paper"
"""


def test_a_plan_is_its_variants_crossed_with_its_set_and_the_seeds(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(PLAN)
    p = plan.load_plan(str(f))
    assert (p.name, p.seeds, p.table, [v.name for v in p.variants]) == ("p", (1, 2), "variants", ["near", "plain"])
    # a dotted key and a table of the scenario file's syntax are the same override
    assert p.variants[0].values == (("world.obstacles", [{"type": "circle", "centre": [1.23, -0.15], "radius": 0.1}]),
                                    ("world.start_error", [0.05, 0.0, 0.01]))
    runs = plan.plan_variants(list(p.variants), p.seeds, list(p.overrides))
    assert [r.run_id for r in runs[:2]] == ["near__arm.feedforward=true__seed=001",
                                            "near__arm.feedforward=true__seed=002"]
    assert len(runs) == 8 and [plan.variant_label(r.variant) for r in runs[::2]] == [
        "near, arm.feedforward=true", "near, arm.feedforward=false", "plain, arm.feedforward=true",
        "plain, arm.feedforward=false"]
    near = runs[0].build()
    assert near.world_obstacles[0].centre == (1.23, -0.15) and near.start_error == (0.05, 0.0, 0.01)
    assert near.params.arm.feedforward is True and near.obstacles == resolve("paper").obstacles  # the map kept
    assert runs[0].fixed == (("world.obstacles", '[{type = "circle", centre = [1.23, -0.15], radius = 0.1}]'),
                             ("world.start_error", "[0.05, 0.0, 0.01]"))
    assert plan.parse_value(runs[0].fixed[0][1]) == p.variants[0].values[0][1]  # the text reads back as the value
    assert runs[-1].build().world_obstacles is None and runs[-1].fixed == ()
    # a --set key the plan's variant sets too is refused, not silently one or the other
    with pytest.raises(ScenarioError, match="world.start_error: set by the plan's variant 'near' and by --set"):
        plan.plan_variants(list(p.variants), (1,), [plan.parse_set("world.start_error=[0.0, 0.0, 0.0]")])


@pytest.mark.parametrize("edit, match", [
    (lambda t: "bogus = 1\n" + t, "bogus: unknown key of a plan"),
    (lambda t: t + "bogus = 1\n", "variant.1.bogus: unknown key of a variant"),
    (lambda t: t.replace('name = "plain"', 'name = "near"'), "'near' is the name of an earlier variant"),
    (lambda t: t.replace('name = "plain"', 'name = "a/b"'), "variant.1.name: must be a file-safe name"),
    (lambda t: t.replace("world.start_error", "world.start_eror"), "variant 'near'.*start_eror.*unknown key"),
    (lambda t: t.replace("centre = [1.23, -0.15]", "centre = [1.23]"), "variant 'near'.*world.obstacles"),
    (lambda t: t[:t.rindex('"paper"')] + '"nosuch"\n', "no shipped scenario 'nosuch'"),
    (lambda t: t.replace('seeds = "1-2"', "seeds = 3"), "seeds: must be a string"),
    (lambda t: t.replace('[variant.set]', 'seed = 3\n[variant.set]'), "variant.0.seed: unknown key of a variant"),
    (lambda t: t.replace('world.start_error =', 'seed = 4\nworld.start_error ='), "seed is set with --seeds"),
    (lambda t: t.replace("[[variant]]", "[[variants]]"), "variants: unknown key"),
    (lambda t: "seeds = [", "not valid TOML"),
])
def test_a_bad_plan_is_one_error_naming_where(tmp_path, edit, match):
    f = tmp_path / "p.toml"
    f.write_text(edit(PLAN))
    with pytest.raises(ScenarioError, match=match):
        plan.load_plan(str(f))


def test_the_shipped_robustness_plan_is_the_tables_rows_on_and_off():
    from deploy.report.robustness import LANDMARKS, ROWS

    p = plan.load_plan("robustness")
    assert [v.name for v in p.variants] == [r.key for r in ROWS] and p.table == "robustness"
    runs = plan.plan_variants(list(p.variants), p.seeds, list(p.overrides))
    assert len(runs) == len(ROWS) * 2 * len(p.seeds) and len(p.seeds) >= 5
    assert {dict(r.setting)[LANDMARKS] for r in runs} == {"true", "false"}
    start = next(r for r in runs if r.name == "start").build()
    assert start.start_error == (0.1414, 0.1414, 0.1) and len(start.obstacles) == 2 and start.world_obstacles is None
    with pytest.raises(ScenarioError, match="no shipped plan 'robustnes'.*robustness"):
        plan.load_plan("robustnes")
