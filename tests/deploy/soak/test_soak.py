"""The soak tool (deploy/soak/runner.py, deploy/soak/analysis.py, ``remanip soak``) and the figures it relies on.

Claims:
- the steady-window histogram is the difference of two cumulative health histograms, and its percentiles
  are those of the ticks in the window only;
- the plant's loop latency (joint_state published -> the torque answering it received) is exactly the
  emulated round trip of the link, and with a clock-triggered PID it adds the wait for the next PID tick;
- scenario overrides are written as TOML the loader reads back, with the override applied;
- the analysis fails a check when a receiver misses too much, or a process's RSS grows too much;
- a short real soak (integration: real processes over Zenoh): every process alive to the end with exit
  status 0, statistics for every task and the loop, bounded loss, bounded RSS growth, the table printed
  and the JSON written. No absolute latency is asserted anywhere: the machine is shared.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import time
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from common.bus import InMemoryBus, Link
from common.clock import VirtualClock
from common.node import run_virtual
from common.scenario import load
from common.stats import EDGES, Histogram
from deploy.cli.exits import NOT_CHECKED
from deploy.factory import make_node
from deploy.report.excursion import DZ, bound
from deploy.report.progress import Progress
from deploy.run.topology import CLI
from deploy.scenarios import resolve
from deploy.soak.analysis import analyse, table, window_hist
from deploy.soak.checks import RSS_GROWTH_MAX_MB
from deploy.soak.runner import ExcursionMeter, SoakOptions, scenario_file, toml_dumps

#: tasks every soak must report on (node/task); loop_latency is the plant's arm-plant histogram
TASKS = ("plant/step", "plant/odom", "plant/scan", "plant/truth", "plant/joint_torque", "arm/cart", "arm/pid",
         "base/step", "plant/loop_latency")


# ---------------------------------------------------------------- window arithmetic

def test_window_histogram_is_the_difference_of_cumulative_bins():
    early, late = Histogram(), Histogram()
    for x in [1e-5] * 900:  # warm-up: fast ticks
        early.add(x)
        late.add(x)
    for x in [3e-3] * 100:  # the window: slow ticks only
        late.add(x)
    first = {"late_hist": list(early.counts), "late_max": early.max}
    last = {"late_hist": list(late.counts), "late_max": late.max}
    h = window_hist(last, first, "late_hist", "late_max")
    assert h.n == 100
    assert h.quantile(0.5) == h.quantile(0.01) == pytest.approx(3e-3, rel=0.26)  # only the window's ticks
    whole = window_hist(last, None, "late_hist", "late_max")
    assert whole.n == 1000 and whole.quantile(0.5) < 1e-4


def test_window_max_is_the_top_bin_of_the_window_not_the_whole_run():
    early, late = Histogram(), Histogram()
    early.add(0.5)  # a stall during warm-up
    late.add(0.5)
    for _ in range(10):
        late.add(2e-4)
    h = window_hist({"hist": late.counts, "max": late.max}, {"hist": early.counts, "max": early.max}, "hist", "max")
    assert h.n == 10 and h.max <= 2e-4 * 10 ** 0.1 and h.max in EDGES


# ---------------------------------------------------------------- loop latency is what the plant says it is

def _plant_arm(trigger: str, d_js: float, d_tau: float, t_end: float = 1.0):
    sc = resolve("loop")
    sc = sc.with_params(arm=dataclasses.replace(sc.params.arm, pid_trigger=trigger))
    clock = VirtualClock()
    links = {"plant/joint_state": Link(delay=d_js), "arm/joint_torque": Link(delay=d_tau)}
    hub = InMemoryBus(clock, links=links)
    plant, arm = make_node("plant", clock, hub.view("plant"), sc), make_node("arm", clock, hub.view("arm"), sc)
    run_virtual(clock, [plant, arm], t_end)
    return plant.loop_latency


@pytest.mark.parametrize("d_js, d_tau", [(0.0011, 0.0007), (0.0004, 0.0025)])
def test_loop_latency_is_the_emulated_round_trip(d_js, d_tau):
    h = _plant_arm("joint_state", d_js, d_tau)
    assert h.n > 900  # nearly every joint state of the second is answered
    assert h.total / h.n == pytest.approx(d_js + d_tau, abs=1e-9) and h.max == pytest.approx(d_js + d_tau, abs=1e-9)


def test_a_clock_triggered_pid_adds_the_wait_for_its_next_tick():
    d_js, d_tau = 0.0025, 0.0004
    h = _plant_arm("clock", d_js, d_tau)
    # published at k ms, received at k + 2.5 ms, answered by the PID tick at k + 3 ms, back 0.4 ms later
    assert h.n > 900 and h.total / h.n == pytest.approx(0.003 + d_tau, abs=1e-6)


# ---------------------------------------------------------------- scenario overrides

def test_scenario_override_round_trips_through_toml(tmp_path):
    f = scenario_file("paper", {"arm": {"pid_trigger": "clock"}, "rates": {"cart_hz": 50.0}}, tmp_path)
    sc, ref = load(f), resolve("paper")
    assert sc.params.arm.pid_trigger == "clock" and sc.params.rates.cart_hz == 50.0
    assert sc.params.arm.odometry_compensation == ref.params.arm.odometry_compensation  # the rest kept
    assert sc.obstacles == ref.obstacles and sc.path.p(0.37).tolist() == ref.path.p(0.37).tolist()
    d = {"a": 1, "b": [1.5, 2.0], "t": {"x": True, "s": "q\"uote"}, "arr": [{"k": 1}, {"k": 2}]}
    assert tomllib.loads(toml_dumps(d)) == d


# ---------------------------------------------------------------- checks of the analysis

def _health(node: str, t: float, stamp: float, counters: dict, n: int) -> dict:
    h = Histogram()
    for _ in range(n):
        h.add(1e-4)
    task = {"period": 1e-3, "n": n, "late_p50": 1e-4, "late_p99": 1e-4, "late_p999": 1e-4, "late_max": 1e-4,
            "exec_p50": 2e-5, "exec_p99": 3e-5, "exec_max": 4e-5, "overruns": 0, "skipped": 0,
            "late_hist": list(h.counts)}
    tasks = {"step": task}
    if node == "plant":
        tasks["loop_latency"] = {"n": n, "p50": 3e-4, "p99": 4e-4, "p999": 5e-4, "max": 6e-4, "mean": 3e-4,
                                 "hist": list(h.counts)}
    return {"node": node, "stamp": stamp, "t": t, "tasks": tasks, "counters": counters}


def _watcher(missed: int, rss_end: float, js_received: int = 10000):
    nodes = ["plant", "arm"]
    w = SimpleNamespace(nodes=nodes, warmup_s=1.0, series={n: [] for n in nodes}, rss_warm={}, cpu_window={},
                        procs={})
    c_plant = {"plant/joint_state:sent": 10000, "plant/odom:sent": 50, "plant/health:sent": 10,
               "arm/joint_torque:missed": missed}
    c_arm = {"arm/joint_torque:sent": 10000, "arm/gripper_ref:sent": 650, "arm/health:sent": 10,
             "plant/joint_state:received": js_received}
    c_plant["arm/joint_torque:received"] = 10000 - missed
    first = {"plant/joint_state:sent": 1000, "arm/joint_torque:sent": 1000, "plant/joint_state:received": 1000,
             "arm/joint_torque:received": 1000}
    w.first = {"plant": _health("plant", 1.0, 1.0, first, 1000), "arm": _health("arm", 1.0, 1.0, first, 1000)}
    w.last = {"plant": _health("plant", 10.0, 10.0, c_plant, 10000), "arm": _health("arm", 10.0, 10.0, c_arm, 10000)}
    for n in nodes:
        w.procs[n] = [[0.5, 10.0, 100.0], [1.5, 20.0, 100.0], [10.0, 20.0, rss_end]]
        w.rss_warm[n] = 100.0
        w.cpu_window[n] = (1.5, 1.0, 10.0, 2.7)
    return w


def _analyse(w):
    outcome = SimpleNamespace(code=0, reason="ran the duration", wall_s=10.0)
    children = {n: {"returncode": 0, "restarts": 0, "killed": False} for n in w.nodes}
    floors = {"loop": [], "pingpong": []}
    rep = analyse(SoakOptions(duration=10.0, warmup_s=1.0), resolve("loop"), w, outcome, children, floors, 10.5, {})
    rep["options"], rep["environment"] = {"warmup_s": 1.0}, {"load_before": [1.0], "load_after": [1.0]}
    return rep


def _progressing(w, span_s: float = 40.0, fling_at: float | None = None):
    """Give the fake watcher a gripper reference that advances (the progress check needs 30 s of it), and the
    excursion meter ground truth and references at 65 Hz over ``span_s``: the gripper 5 mm off its reference (z 1 mm),
    and, from ``fling_at`` [s] for 0.3 s, 0.5 m off it, 0.3 m of that in z."""
    w.progress = Progress(arc_length=4.0, repeat=True)
    for k in range(int(span_s) + 1):
        w.progress.add(float(k), (0.01 * k) % 1.0, 0.01)
    w.excursion = m = ExcursionMeter()
    for k in range(int(span_s * 65)):
        t = k / 65.0
        rdg = np.array([0.1 * t, 0.0, 0.5])
        off = [0.4, 0.0, 0.3] if fling_at is not None and fling_at <= t < fling_at + 0.3 else [0.005, 0.0, 0.001]
        m.ref(SimpleNamespace(t_plant=100.0 + t - 0.002, r_dg=rdg))
        m.truth(t, SimpleNamespace(stamp=100.0 + t, inc=1, r_g=rdg + off, v_b=np.array([0.1, 0.0])))
        if k % 65 == 0:
            m.pair(t - 0.5, w.warmup_s)  # as the sampler does, once a second
    m.pair(span_s, w.warmup_s)
    return w


def test_the_soak_reports_the_excursion_every_minute_and_fails_the_minute_beyond_its_bound():
    rep = _analyse(_progressing(_watcher(missed=0, rss_end=101.0), span_s=130.0, fling_at=70.0))
    exc = rep["excursion"]
    assert [r["minute"] for r in exc["minutes"]] == [0, 1, 2]
    assert exc["steady"] == pytest.approx(0.0051, abs=1e-4)  # the median: the fling does not raise its own bound
    m0, m1, m2 = exc["minutes"]
    assert m0["passed"] and m2["passed"] and not m1["passed"]
    assert m0["e"] == pytest.approx(0.0051, abs=1e-4)
    assert m1["e"] == pytest.approx(0.5) and m1["e_z"] == pytest.approx(0.3)
    prm = resolve("loop").params  # the base's speed of the minute (0.1 m/s) in the bound, the window's steady error
    assert m1["bound"] == pytest.approx(bound(prm, exc["steady"], exc["steady_z"], 0.1).total)
    assert m1["bound_z"] == pytest.approx(exc["steady_z"] + DZ)
    assert rep["checks"]["excursion"]["passed"] is False and "minute 1: 0.500 m" in rep["checks"]["excursion"]["detail"]
    assert rep["passed"] is False and "1: 0.500 z 0.300" in table(rep)


def test_analysis_passes_a_clean_run_and_fails_loss_and_rss_growth():
    rep = _analyse(_progressing(_watcher(missed=0, rss_end=101.0)))
    assert rep["passed"] is True, rep["checks"]
    assert rep["tasks"]["plant/step"]["n"] == 9000  # the window only
    assert rep["real_time_ratio"] == pytest.approx(9000 * 1e-3 / 9.0)
    assert rep["processes"]["plant"]["cpu_mean"] == pytest.approx(100 * 1.7 / 8.5)
    assert "soak PASSED" in table(rep)
    bad = _analyse(_progressing(_watcher(missed=50, rss_end=100.0 + RSS_GROWTH_MAX_MB + 1)))
    assert bad["passed"] is False and not bad["checks"]["loss"]["passed"] and not bad["checks"]["rss"]["passed"]
    assert bad["checks"]["processes"]["passed"] and bad["checks"]["statistics"]["passed"]
    assert "arm/joint_torque -> plant: 50 of 10000 missed" in bad["checks"]["loss"]["detail"]


def test_a_clean_run_whose_progress_was_not_checked_is_not_a_pass():
    rep = _analyse(_watcher(missed=0, rss_end=101.0))  # no gripper reference watched: progress not checked
    assert rep["checks"]["progress"]["passed"] is None and rep["not_checked"] == ["progress", "excursion"]
    assert rep["passed"] is None
    assert "soak NOT PASSED: no check failed, but not checked: progress, excursion" in table(rep)
    assert "soak PASSED" not in table(rep)


def test_the_loss_check_covers_a_topic_exactly_when_the_scenario_switches_it_on():
    def loss_detail(scenario: str) -> str:
        w = _watcher(missed=0, rss_end=100.0)
        w.nodes.append("base")  # a base that reports nothing sent
        w.first["base"], w.last["base"] = _health("base", 1.0, 1.0, {}, 10), _health("base", 10.0, 10.0, {}, 100)
        w.procs["base"], w.rss_warm["base"], w.cpu_window["base"] = w.procs["arm"], 100.0, w.cpu_window["arm"]
        outcome = SimpleNamespace(code=0, reason="ran the duration", wall_s=10.0)
        children = {n: {"returncode": 0, "restarts": 0, "killed": False} for n in w.nodes}
        rep = analyse(SoakOptions(duration=10.0, warmup_s=1.0), resolve(scenario), w, outcome, children,
                      {"loop": [], "pingpong": []}, 10.5, {})
        return rep["checks"]["loss"]["detail"]

    assert resolve("tracking").params.localisation.landmarks and not resolve("loop").params.localisation.landmarks
    assert "base/pose_est: no sent count from base" in loss_detail("tracking")
    assert "base/cmd_vel: no sent count from base" in loss_detail("loop")
    assert "base/pose_est" not in loss_detail("loop")  # switched off there: nobody publishes it


def test_a_stream_that_stops_fails_the_loss_check_without_any_gap():
    ok = _analyse(_watcher(missed=0, rss_end=100.0))
    row = next(r for r in ok["loss"] if r["topic"] == "plant/joint_state" and r["receiver"] == "arm")
    assert row["delivered"] == pytest.approx(1.0) and row["dropped"] == {} and row["received"] == 10000
    stalled = _analyse(_watcher(missed=0, rss_end=100.0, js_received=1200))  # the arm stopped hearing joint states
    row = next(r for r in stalled["loss"] if r["topic"] == "plant/joint_state" and r["receiver"] == "arm")
    assert row["missed"] == 0 and row["delivered"] == pytest.approx(200 / 9000)
    assert not stalled["checks"]["loss"]["passed"] and "received at 2 %" in stalled["checks"]["loss"]["detail"]


# ---------------------------------------------------------------- a short real soak

#: [-] plant time / wall time below which the plant was starved of CPU (the soak's real_time target)
REAL_TIME_MIN = 0.99


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_short_soak_runs_every_process_to_the_end_with_statistics_and_bounded_loss_and_memory(tmp_path):
    """A 20 s soak must pass what the product promises (deploy/soak/runner.CHECKS): every process to the end with
    status 0, statistics for every task and the loop, loss at most LOSS_MAX (0.1 %) per topic and receiver and every
    stream accepted at >= 80 % of its rate, RSS growth bounded; and the arm answers every joint state it receives
    with a torque, but those that arrive later than its torque timeout (rt_arm/node.py: ``joint_state_late``, the
    backlog of a stall, not answered by design): torques sent + late >= joint states received, within 0.5 %.

    What a loaded 2-core VM can break without a defect, and is therefore asserted only while the plant keeps real
    time (REAL_TIME_MIN): the health check's freshness (the last health at most 3 s before the end). At load 13
    (other engineers' test suites) the plant got an eighth of a core against the 0.3 it needs, ran at 0.56 of real time,
    caught its 1 kHz steps up in bursts and sent its last health 5.4 s before the end; loss and delivery still held
    (the low-latency transport: docs/performance.md, "Loss figures"). Such a run may exit 1 for the health check
    alone, and no other. How many joint states come late is load-bound too (measured at load 25: 12 % of those
    received, the plant at 0.91 of real time; in another, with real time kept, the loop-latency histogram held
    75 % of the window's joint states) and is printed, not asserted."""
    out = tmp_path / "soak.json"
    p = subprocess.run(CLI + ["soak", "--duration", "20", "--floor-seconds", "2", "--warmup", "5",
                              "--json", str(out)], capture_output=True, text=True, timeout=220,
                       stdin=subprocess.DEVNULL)
    for section in ("task lateness", "histograms", "loss: topic -> receiver", "process", "checks", "targets"):
        assert section in p.stdout, p.stderr[-3000:]
    rep = json.loads(out.read_text())
    failed = {k for k, c in rep["checks"].items() if c["passed"] is False}
    # 20 s is too short for the progress window (30 s): the soak must say so, never call it a pass
    progress = rep["checks"]["progress"]
    assert progress["passed"] is None and "not checked" in progress["detail"], progress
    rtr = rep["real_time_ratio"]
    starved = rtr is None or rtr < REAL_TIME_MIN
    print(f"soak: exit {p.returncode}, failed checks {sorted(failed) or 'none'}, real-time ratio {rtr}, "
          f"excursion {rep['checks']['excursion']['detail']}")
    assert rep["excursion"]["minutes"], rep["checks"]["excursion"]  # measured, every minute of the window
    # a starved plant catches up in bursts: the gripper's excursion then is the plant's defect (docs/reliability.md,
    # finding 17), reported by this check; with the plant keeping real time it must hold
    assert failed <= ({"health", "excursion"} if starved else set()), {k: rep["checks"][k]["detail"] for k in failed}
    assert p.returncode == (1 if failed else NOT_CHECKED), p.stderr[-3000:]  # progress not checked: no pass
    if "health" in failed:  # late, never missing
        assert {"plant", "arm", "base"} <= set(rep["counters"]), rep["checks"]["health"]
    assert all(c["returncode"] == 0 and not c["restarts"] for c in rep["children"].values()), rep["children"]
    for k in TASKS:
        assert rep["tasks"][k]["n"] > 0, k
        if rep["tasks"][k]["kind"] == "periodic":
            assert rep["tasks"][k]["late_p99"] >= rep["tasks"][k]["late_p50"] >= 0.0
    assert all(r["sent"] for r in rep["loss"]), rep["loss"]
    arm = rep["counters"]["arm"]  # one health message: the counts agree up to what is in flight
    received, late = arm["plant/joint_state:received"], arm.get("joint_state_late", 0)
    sent = arm["arm/joint_torque:sent"]  # the answers, and the brake requests of a joint-state silence, if any
    print(f"soak: the arm received {received} joint states, sent {sent} torques, {late} joint states late")
    assert sent + late + arm.get("joint_state_nonfinite", 0) >= 0.995 * received - 2, arm  # none left unanswered
    for n in ("plant", "arm", "base"):
        assert rep["processes"][n]["rss_growth_mb"] < RSS_GROWTH_MAX_MB, rep["processes"][n]
        assert len(rep["processes"][n]["series"]) >= 10  # sampled over time
    assert rep["floors"]["loop"]["n"] > 0 and rep["floors"]["pingpong"]["n"] > 0
    assert set(rep["targets"]) >= {"loop_latency", "cpu", "real_time"}


@pytest.mark.integration
@pytest.mark.timeout(200)
def test_a_two_host_soak_runs_through_both_routers_and_loses_nothing(tmp_path):
    """``remanip soak --two-host``: the soak of the two-host profile (a router per host, the arm-plant loop
    through router_rt), its own session opened once the routers accept. Every process (routers too) to the end with
    status 0, a loop-latency histogram beside the ping-pong floor, and the loss check held (at most 0.1 % per topic
    and receiver). With the profile's old files (every message express on the queued transport) one 30 s soak lost
    137 of 30002 joint states (load 1.5) and another 2 (load 4.9): it varies, so this test need not fail on them;
    ``test_nothing_the_two_host_profile_sends_or_forwards_is_express`` does (docs/reliability.md, "A late joiner
    got nothing"; the runs: docs/journal/reliability-log.md, its third pass). Only the health check's freshness may
    fail, and only on a starved machine (as in the mesh soak's test)."""
    out = tmp_path / "soak.json"
    p = subprocess.run(CLI + ["soak", "--two-host", "--duration", "15", "--floor-seconds", "2",
                              "--warmup", "5", "--json", str(out)], capture_output=True, text=True, timeout=190,
                       stdin=subprocess.DEVNULL)
    assert out.is_file(), (p.stdout[-2000:], p.stderr[-3000:])
    rep = json.loads(out.read_text())
    assert {"router_rt", "router_linux", "plant", "arm", "base"} <= set(rep["children"]), rep["children"]
    assert all(c["returncode"] == 0 and not c["restarts"] for c in rep["children"].values()), rep["children"]
    failed = {k for k, c in rep["checks"].items() if c["passed"] is False}
    rtr = rep["real_time_ratio"]
    starved = rtr is None or rtr < REAL_TIME_MIN
    assert failed <= ({"health"} if starved else set()), {k: rep["checks"][k]["detail"] for k in failed}
    assert rep["tasks"]["plant/loop_latency"]["n"] > 0 and rep["floors"]["pingpong"]["n"] > 0


def test_soak_refuses_bad_options():
    for args, msg in ((["--duration", "0"], "--duration"), (["--pid-trigger", "never"], "--pid-trigger"),
                      (["--tune", "{nope"], "--tune"), (["--tune", '{"spin": 1}'], "--tune"),
                      (["--warmup", "30", "--duration", "10"], "--warmup")):
        p = subprocess.run(CLI + ["soak", *args], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
        assert p.returncode == 2 and msg in p.stderr, (args, p.stderr)



def test_a_process_that_has_exited_but_is_not_reaped_gives_no_rss_sample():
    """A zombie reads RSS 0: sampled at the end of a soak it made the plant's 'RSS end' 0.0 MB (growth -384 MB)."""
    from deploy.soak.runner import Watcher

    w = Watcher(InMemoryBus(VirtualClock()), [], warmup_s=0.0, sample_s=1.0)
    live = subprocess.Popen(["sleep", "30"])
    gone = subprocess.Popen(["true"])
    try:
        for _ in range(100):  # until the kernel has made it a zombie
            if subprocess.run(["ps", "-o", "stat=", "-p", str(gone.pid)], capture_output=True, text=True
                              ).stdout.startswith("Z"):
                break
            time.sleep(0.02)
        w.sample({"live": live.pid, "gone": gone.pid})
    finally:
        live.kill()
        live.wait()
        gone.wait()
    assert "gone" not in w.procs
    assert w.procs["live"][0][2] > 0.0
