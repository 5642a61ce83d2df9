"""Cost of one base step: ``python -m deploy.bench.bench_base [--calls N] [--repeat R]``.

Measures, in one run on this machine (figures, never assertions: the VM is shared and noisy), per call:

- floor: one bare numpy ufunc on a 720-element array (``np.cos``) [us];
- perceive: :func:`base_host.perception.perceive` of a noisy 720-ray scan of the plant's own laser
  (a circle and a wall in view) [us];
- behaviours: arm coordination, obstacle avoidance and arbitration on fixed inputs [us];
- step: one ``BaseNode.step()`` (staleness checks, perception, behaviours, arbitration, publishing
  cmd_vel on the in-memory bus) with fresh inputs [us];

- fusion: the laser localisation's work per odometry sample (``Localiser.odometry`` with the two scans held
  since the previous sample: segments, circle fits, matching, the filter) on a drive along a line past three
  circles of one radius, the fault suite's workload (``deploy.faults.registry``), where a scan shows up to three
  circle arcs [us]; the base node's ``localise`` task does this once per odometry sample (docs/reliability.md,
  finding 15);

p50 and p99 of each, and each p50 against the floor's. Target: step <= 2 ms (the 2 Hz loop has 500 ms);
the verdict is given for p50 and p99 separately. On a shared VM the wall-clock p99 is mostly preemption,
so the p99 of the thread's CPU time (``time.thread_time``) is printed beside it.
The candidates interleave round by round so they all see the same machine load; scans cycle through
50 poses so no result is reused.
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from base_host.arbitration import arbitrate
from base_host.behaviours import arm_coordination, obstacle_avoidance
from base_host.landmarks import landmark_map
from base_host.localisation import Localiser
from base_host.node import BaseNode
from base_host.perception import perceive
from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import GripperRef, Odom, Scan
from common.obstacles import CircleObstacle, WallObstacle
from common.paths import Line
from common.scenario import Scenario
from sim_plant.sensors import Laser

TARGET_US = 2000.0


def scenario() -> Scenario:
    """A circle close by and a wall in range, so the scan has two obstacles to cluster."""
    return Scenario(name="bench", path=Line((0.5, 0.0, 0.0), (1.5, 0.0, 0.0)),
                    obstacles=(CircleObstacle((1.0, -0.1), 0.1), WallObstacle((-1.0, -1.2), (3.0, -1.2))),
                    base_start=(0.0, -0.6, 0.0), seed=1)


def drive(rates_scan: int = 2, samples: int = 300) -> tuple[Scenario, list[tuple[float, tuple[float, float, float]]],
                                                               list[tuple[float, Scan]]]:
    """The fusion's workload: the base driving 0.1 m/s along y = -0.6 past three circles of radius 0.1 m at
    x = 1.5, 4.0, 6.5 (the fault suite's), ``samples`` odometry samples at 5 Hz (exact) and ``rates_scan`` noisy
    720-ray scans per sample; returns the scenario, the odometry (stamp, pose) and the scans (stamp, scan)."""
    obstacles = tuple(CircleObstacle((x, -0.15), 0.1) for x in (1.5, 4.0, 6.5))
    sc = Scenario(name="bench-fusion", path=Line((0.0, 0.0, 0.0), (10.0, 0.0, 0.0)), obstacles=obstacles,
                  base_start=(0.0, -0.6, 0.0), seed=1)
    pp = sc.params.plant
    laser = Laser(obstacles, pp.laser_rays, pp.laser_range_max, pp.laser_noise, np.random.default_rng(2))
    dt = 0.2 / rates_scan
    odom = [(0.2 * k, (0.02 * k, -0.6, 0.0)) for k in range(samples)]
    scans = []
    for j in range(samples * rates_scan):
        x = 0.1 * dt * j
        scans.append((dt * j, Scan(laser.angle_min, laser.angle_step, laser.scan(x, -0.6, 0.0), laser.range_max)))
    return sc, odom, scans


def bench_fusion(repeat: int = 5, samples: int = 300) -> tuple[float, float, float, float]:
    """(p50, p99, p99 of thread CPU time) [us] of the fusion per odometry sample, and landmarks fused per scan."""
    sc, odom, scans = drive(samples=samples)
    L, B, sf = sc.params.localisation, sc.params.base, sc.params.safety
    lmap = landmark_map(sc.obstacles)
    out, out_cpu, per_scan = [], [], 0.0
    pc, tc = time.perf_counter, time.thread_time
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeat):
            loc = Localiser(lmap, L, B.range_min, sf.odom_stale_s)
            i = 0
            for t, pose in odom:
                while i < len(scans) and scans[i][0] <= t + 1e-9:
                    loc.scan(scans[i][1], scans[i][0])
                    i += 1
                c0 = tc()
                t0 = pc()
                loc.odometry(pose, t)
                t1 = pc()
                out_cpu.append(tc() - c0)
                out.append(t1 - t0)
            per_scan = loc.counts["matched"] / max(loc.counts["scans"], 1)
            gc.collect()
    finally:
        gc.enable()
    return (*percentiles(out), percentiles(out_cpu)[1], per_scan)


def percentiles(samples: list[float]) -> tuple[float, float]:
    """(p50, p99) [us] of durations [s]."""
    a = np.asarray(samples) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def bench(calls: int = 2000, repeat: int = 5) -> dict[str, tuple[float, float, float]]:
    """(p50, p99, p99 of thread CPU time) [us] per candidate: floor, perceive, behaviours, step."""
    sc = scenario()
    pp, B, P = sc.params.plant, sc.params.base, sc.params.paper
    laser = Laser(sc.obstacles, pp.laser_rays, pp.laser_range_max, pp.laser_noise, np.random.default_rng(1))
    poses = [(0.4 + 0.005 * i, -0.4, 0.1) for i in range(50)]
    scans = [Scan(laser.angle_min, laser.angle_step, laser.scan(*p), laser.range_max) for p in poses]

    clock = VirtualClock()
    hub = InMemoryBus(clock)
    node = BaseNode(clock, hub.view("base"), sc)
    hub.view("plant").latest("base/cmd_vel")  # a subscriber, so commands are really delivered
    feed = hub.view("feed")
    odom_pub, scan_pub, ref_pub = (feed.publisher(t) for t in ("plant/odom", "plant/scan", "arm/gripper_ref"))
    ref = GripperRef(r_dg=np.array([1.6, -0.2, 0.0]), s=0.3, C=1.0, r_g=np.zeros(3), r_b=np.zeros(3))
    floor_x = np.linspace(-np.pi, np.pi, pp.laser_rays)
    r_dgb, p_o = np.array([0.9, 0.3, 0.05]), np.array([0.25, 0.1])

    def floor(i: int) -> None:
        np.cos(floor_x)

    def perception(i: int) -> None:
        perceive(scans[i % len(scans)], poses[i % len(poses)], B)

    def behaviours(i: int) -> None:
        arbitrate(arm_coordination(r_dgb, P), obstacle_avoidance(np.zeros(2), p_o, P), P, B, 0)

    def feed(i: int) -> None:  # not timed: the bus delivers between ticks
        clock.t += 0.5
        odom_pub.put(Odom(*poses[i % len(poses)]))
        scan_pub.put(scans[i % len(scans)])
        ref_pub.put(ref)

    def step(i: int) -> None:
        node.step()

    candidates = {"floor": (floor, None), "perceive": (perception, None), "behaviours": (behaviours, None),
                  "step": (step, feed)}
    samples: dict[str, list[float]] = {k: [] for k in candidates}
    cpu: dict[str, list[float]] = {k: [] for k in candidates}
    pc, tc = time.perf_counter, time.thread_time
    gc.collect()
    gc.disable()  # as under run_wall: the collector runs only in the slack between ticks
    try:
        for _ in range(repeat):
            for name, (fn, before) in candidates.items():
                out, out_cpu = samples[name], cpu[name]
                for i in range(calls):
                    if before is not None:
                        before(i)
                    c0 = tc()
                    t0 = pc()
                    fn(i)
                    t1 = pc()
                    out_cpu.append(tc() - c0)
                    out.append(t1 - t0)
                gc.collect()
    finally:
        gc.enable()
    assert node.last is not None and node.last.reason == "", node.last  # the full path ran, not a safety stop
    return {k: (*percentiles(v), percentiles(cpu[k])[1]) for k, v in samples.items()}


def main() -> None:  # pragma: no cover - manual tool
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000, help="calls per candidate per round")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved rounds")
    ap.add_argument("--samples", type=int, default=300, help="odometry samples of the fusion's drive")
    a = ap.parse_args()
    r = bench(a.calls, a.repeat)
    fusion = bench_fusion(a.repeat, a.samples)
    f50 = r["floor"][0]
    print(f"base step cost ({a.repeat} rounds x {a.calls} calls, 720-ray scan)")
    labels = {"floor": "floor: np.cos on 720 values", "perceive": "perceive (720 rays, 2 obstacles)",
              "behaviours": "behaviours + arbitration", "step": "BaseNode.step (all, cmd_vel out)"}
    for k, label in labels.items():
        p50, p99, c99 = r[k]
        print(f"  {label:36s} p50 {p50:8.1f} us   p99 {p99:8.1f} us   cpu p99 {c99:8.1f} us   {p50 / f50:6.1f} x floor")
    step50, step99, cpu99 = r["step"]

    def verdict(x: float) -> str:
        return f"{'met' if x <= TARGET_US else 'NOT met'} ({x / TARGET_US:.1%} of it)"

    print(f"  target: step <= {TARGET_US:.0f} us: p50 {verdict(step50)}; cpu p99 {verdict(cpu99)}; wall p99 "
          f"{verdict(step99)}, the gap to cpu p99 being preemption on this shared machine")
    print("  (the 2 Hz base period is 500000 us)")
    p50, p99, c99, per_scan = fusion
    print(f"laser localisation, fusion per odometry sample ({a.repeat} x {a.samples} samples, two scans each, "
          f"three circles in the map, {per_scan:.2f} landmarks fused per scan)")
    print(f"  {'fusion per odometry sample':36s} p50 {p50:8.1f} us   p99 {p99:8.1f} us   cpu p99 {c99:8.1f} us   "
          f"{p50 / f50:6.1f} x floor   {p50 / step50:5.2f} x step")
    print(f"  (the odometry period is 200000 us: {p50 / 200000:.2%} of it at p50)")

if __name__ == "__main__":  # pragma: no cover
    main()
