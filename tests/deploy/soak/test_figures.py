"""The soak's stable figures (deploy/soak/figures.py): every documented key, values taken from the task rows,
process rows and floors of the same report, None where nothing was measured; issue 15's targets on them."""

from __future__ import annotations

import pytest

from deploy.soak.figures import FIGURES, TARGETS_15, figures

TASKS = {"plant/step": {"kind": "periodic", "exec_p50": 3e-5, "late_p99": 8e-5, "overrun_ratio": 1e-5},
         "arm/pid": {"kind": "message", "exec_p50": 2e-5},
         "plant/loop_latency": {"kind": "histogram", "n": 100, "p50": 2.4e-4}}
PROCS = {"plant": {"cpu_mean": 20.0}, "arm": {"cpu_mean": 10.0}, "base": {"cpu_mean": 2.0},
         "soak": {"cpu_mean": 50.0}}
FLOORS = {"pingpong": {"p50": 2e-4}, "loop_catch_up": {"p99": 4e-5}}


def test_figures_carry_every_documented_key_from_the_report():
    f = figures(TASKS, PROCS, FLOORS, 0.999)
    assert list(f) == list(FIGURES)
    assert f["plant_step_exec_p50_s"] == 3e-5 and f["arm_answer_exec_p50_s"] == 2e-5
    assert f["loop_latency_over_pingpong"] == pytest.approx(1.2)
    assert f["plant_step_late_p99_over_floor"] == pytest.approx(2.0)
    assert f["cpu_system_cores"] == pytest.approx(0.32)  # the soak's own CPU is not the system's
    assert f["real_time_ratio"] == 0.999


def test_figures_not_measured_are_none():
    f = figures({}, {"plant": {"cpu_mean": 20.0}}, {"pingpong": None, "loop_catch_up": None}, None)
    assert f["plant_step_exec_p50_s"] is None and f["loop_latency_over_pingpong"] is None
    assert f["cpu_system_cores"] is None and f["cpu_plant_cores"] == pytest.approx(0.2)


def test_issue_15_targets_name_existing_figures():
    assert {key for key, *_ in TARGETS_15.values()} <= set(FIGURES)


def test_the_loop_latency_tail_starts_at_the_first_bin_edge_from_a_multiple_of_the_floor():
    from common.stats import EDGES, Histogram
    from deploy.soak.analysis import TAIL_FROM, tail_shares

    h = Histogram()
    for x in [3e-4] * 96 + [9e-4] + [1.2e-3] * 2 + [2e-3]:
        h.add(x)
    rows = tail_shares(h.counts, TAIL_FROM * 2e-4)  # a ping-pong p50 of 0.2 ms: from 0.5 ms on
    assert [e for e, _ in rows] == [EDGES[27], EDGES[28], EDGES[29], EDGES[30]]  # 0.50, 0.63, 0.79, 1.0 ms
    assert [x for _, x in rows] == pytest.approx([0.04, 0.04, 0.04, 0.03])
    assert tail_shares(Histogram().counts, 5e-4) == []
