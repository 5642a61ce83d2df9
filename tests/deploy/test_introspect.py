"""What `remanip top` and `remanip topic echo` show a person: units, bounds, marks, aligned fields (no bus here:
the rendering of rows and messages; tests/deploy/cli/test_topic.py runs both against a real `remanip run`)."""

from __future__ import annotations

import threading

import numpy as np
from rich.console import Console

from common.messages import GripperRef, Health, Scan, to_wire
from deploy.introspect import COLUMNS, MARK, NodeRow, echo_block, render


def _text(renderable, width: int = 140) -> str:
    c = Console(width=width, record=True, color_system=None)
    c.print(renderable)
    return c.export_text()


def _row(text: str, task: str) -> str:
    return next(line for line in text.splitlines() if f" {task} " in line)


ROWS = [NodeRow("plant", True, 0.4, {
    "step": dict(rate=1000.0, period=0.001, late_p99=0.0012, exec_p99=0.00004, overruns=24, skipped=2, n=100000,
                 budget=0.001),
    "truth": dict(rate=52.0, period=1 / 65, late_p99=0.0001, exec_p99=0.0002, overruns=0, skipped=0, n=6500,
                  budget=1 / 65),
    "loop_latency": dict(interval=True, n=1000, p50=0.0004, p99=0.002, max=0.01)}, {"plant/odom:late": 3}),
    NodeRow("arm", True, 0.5, {"pid": dict(rate=998.0, period=None, late_p99=None, exec_p99=0.00003, overruns=0,
                                           skipped=0, n=1000, budget=0.001)}, {}),
    NodeRow("base", False, 5.0, {}, {})]


def test_top_shows_each_figure_beside_its_bound_and_marks_what_is_out_of_it():
    text = _text(render(ROWS, "remanip top: robot r"))
    step = _row(text, "step")
    assert "1000.0 (1000)" in step  # the rate beside its target
    assert f"1.20{MARK} (<=1.00)" in step  # lateness p99 over one period
    assert "0.04 (<=1.00)" in step  # execution p99 within its period
    assert "24 = 0.02 %" in step  # overruns with their share of the ticks
    truth = _row(text, "truth")
    assert f"52.0{MARK} (65)" in truth and MARK not in truth.split("(65)")[1]  # 52 of 65 Hz: out; the rest: in
    assert "998.0 (-)" in _row(text, "pid")  # run by messages: no target rate
    assert f"NO{MARK} (5 s)" in text  # base: not alive, health 5 s old
    assert "loop_latency" in text.split("intervals the nodes measure [ms]")[1]  # a histogram is no loop
    assert "loop_latency" not in text.split("intervals the nodes measure")[0]
    for col in ("rate [Hz]", "[ms] (bound)", "overruns"):
        assert col in text
    legend = " ".join(text.split())
    assert all(f"{k}: {' '.join(v.split())}" in legend for k, v in COLUMNS.items())  # the legend line


def test_top_colours_out_of_bounds_red():
    c = Console(width=140, color_system="standard", force_terminal=True)
    with c.capture() as cap:
        c.print(render(ROWS, "t"))
    ansi = cap.get()
    assert "\x1b[1;31m1.20!" in ansi  # bold red
    assert "\x1b[1;31m0.04" not in ansi and "0.04" in ansi


def test_echo_prints_one_aligned_block_at_the_units_precision():
    m = GripperRef(r_dg=np.array([1.23456789, 0.5, -0.1]), s=0.123456, C=1.0, r_g=np.array([1.2, 0.5, -0.1]),
                   r_b=np.zeros(3), done=False, t_plant=12.3456789)
    m.stamp, m.seq, m.sender, m.inc = 1000.123456, 5, "arm", 7
    block = echo_block("arm/gripper_ref", to_wire(m), 990.0, "since the run started")
    lines = block.splitlines()
    assert lines[0] == "arm/gripper_ref #5 from arm at 10.123 s since the run started"
    assert lines[1] == "  r_dg     [1.235, 0.500, -0.100] m"
    assert "  s        0.123" in lines and "  done     no" in lines and "  t_plant  12.346 s" in lines
    assert not any(line.split()[0] in ("inc", "stamp", "v", "seq", "sender") for line in lines[1:])  # in the head
    assert "1.23456789" not in block
    cols = {line.index(line.split()[1]) for line in lines[1:]}
    assert len(cols) == 1, block  # the values in one column


def test_echo_summarises_long_vectors_and_nested_maps():
    s = Scan(angle_min=-1.5, angle_step=0.01, ranges=np.linspace(0.4, 8.0, 361), range_max=8.0)
    block = echo_block("plant/scan", to_wire(s), None, "")
    assert "ranges      361 values: min 0.400, median 4.200, max 8.000 m" in block
    h = Health(node="plant", tasks={"step": {"period": 0.001, "n": 10, "late_p99": 0.00042, "late_hist": [1, 2]},
                                    "loop_latency": {"n": 5, "p99": 0.002, "hist": [3, 2]}},
               counters={"plant/odom:late": 3})
    block = echo_block("plant/health", to_wire(h), None, "")
    assert "late_p99  0.420 ms" in block and "period    1.000 ms" in block and "hist" not in block
    assert "p99  2.000 ms" in block
    assert "plant/odom:late  3" in block


def test_a_task_run_by_messages_has_no_target_lateness_or_budget():
    from common.messages import Health
    from deploy.introspect import HealthTable

    table = HealthTable.__new__(HealthTable)  # its rows without a bus: two health messages of one node
    table._lock, table.bus = threading.Lock(), type("Bus", (), {"alive_nodes": lambda self: {"arm"}})()
    pid = {"period": 1.0, "n": 1000, "late_p99": 0.0, "exec_p99": 0.0001, "overruns": 0, "skipped": 0,
           "trigger": "message"}
    cart = {"period": 1 / 65, "n": 65, "late_p99": 0.0004, "exec_p99": 0.001, "overruns": 0, "skipped": 0}
    first = Health(node="arm", tasks={"pid": {**pid, "n": 0}, "cart": {**cart, "n": 0}}, counters={})
    second = Health(node="arm", tasks={"pid": pid, "cart": cart}, counters={})
    first.stamp, second.stamp = 10.0, 11.0
    table._prev, table._last = {"arm": first}, {"arm": (0.0, second)}
    (row,) = table.rows()
    assert row.tasks["pid"]["rate"] == 1000 and row.tasks["pid"]["budget"] is None
    assert row.tasks["pid"]["late_p99"] is None and row.tasks["cart"]["budget"] == 1 / 65
    line = _row(_text(render([row], "t")), "pid")
    assert "<=" not in line and "1000.0 (-)" in line
