"""Shared by the deploy tests: private caches, and a synthetic but real message stream recorded by the bridge.

The stream is published by two tiny nodes on an InMemoryBus and a VirtualClock: ``plant`` (Truth at
65 Hz, Scan at 10 Hz, Odom at 5 Hz, CmdVel at 2 Hz) and ``arm`` (GripperRef at 65 Hz). The reference
runs along the scenario's path with s = t / T_PATH; the true gripper is off the reference by
A (1 + sin(2 pi 5 t)) along x (a 5 Hz ripple of amplitude A); the base follows the reference at a
fixed offset with a slowly turning heading, then stops when the path is done; C = 0 for
C_ZERO = [8, 10) s. Everything published is kept, to compare with what is read back.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.messages import CmdVel, GripperRef, Odom, Scan, Truth
from common.node import Node, run_virtual
from common.scenario import Scenario, load

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
T_PATH = 20.0  #: [s] time to run the path
T_END = 22.0  #: [s] end of the synthetic run
RIPPLE_A = 0.004  #: [m] amplitude A of the 5 Hz ripple
RIPPLE_HZ = 5.0
C_ZERO = (8.0, 10.0)  #: [s] C = 0 in this interval
OFFSET = np.array([-0.1, -0.55, 0.0])  #: [m] base position relative to the reference (before mount)
MOUNT_XY = (0.05, -0.02)  #: [m] joint-1 axis in the base frame (non-zero on purpose)


def _caches(mp: pytest.MonkeyPatch, tmp_path_factory) -> None:
    base = tmp_path_factory.getbasetemp() / "caches"
    for var in ("XDG_CACHE_HOME", "XDG_DATA_HOME", "XDG_CONFIG_HOME"):
        d = base / var.lower()
        d.mkdir(parents=True, exist_ok=True)
        mp.setenv(var, str(d))
    # matplotlib's font cache takes seconds to build: keep it between sessions, where `remanip report` keeps it
    mpl = Path(tempfile.gettempdir()) / "remanip-matplotlib"
    mpl.mkdir(exist_ok=True)
    mp.setenv("MPLCONFIGDIR", str(mpl))


@pytest.fixture(autouse=True)
def _private_caches(monkeypatch, tmp_path_factory):
    """Rerun and matplotlib write caches under $HOME unless told otherwise."""
    _caches(monkeypatch, tmp_path_factory)


def synthetic_scenario() -> Scenario:
    sc = load(SCENARIOS / "paper.toml")
    return sc.with_params(plant=dataclasses.replace(sc.params.plant, mount_xy=MOUNT_XY))


def s_of(t: float) -> float:
    return min(t / T_PATH, 1.0)


def base_pose(t: float, sc: Scenario) -> np.ndarray:
    r = sc.path.p(s_of(t)) + OFFSET
    return np.array([r[0], r[1], 0.2 * math.sin(0.3 * min(t, T_PATH))])


class FakeArm(Node):
    """Publishes GripperRef at 65 Hz along the path."""

    name = "arm"

    def __init__(self, clock, bus, sc: Scenario, log: dict) -> None:
        super().__init__(clock, bus)
        self.sc, self.log = sc, log
        self.pub = self.publisher("arm/gripper_ref")
        self.every(sc.params.rates.cart_hz, self.tick)

    def tick(self) -> None:
        t = self.clock.now()
        s = s_of(t)
        r_dg = self.sc.path.p(s)
        C = 0.0 if C_ZERO[0] <= t < C_ZERO[1] else 1.0
        m = self.pub.put(GripperRef(r_dg=r_dg, s=s, C=C, r_g=r_dg + np.array([0.001, 0.0, 0.0]),
                                    r_b=base_pose(t, self.sc), done=s >= 1.0))
        self.log.setdefault("ref", []).append((t, *r_dg, s, C))
        assert m.stamp == t


class FakePlant(Node):
    """Publishes Truth at 65 Hz, Scan at 10 Hz, Odom at 5 Hz and CmdVel at 2 Hz."""

    name = "plant"

    def __init__(self, clock, bus, sc: Scenario, log: dict) -> None:
        super().__init__(clock, bus)
        self.sc, self.log = sc, log
        self.truth, self.scan_pub = self.publisher("plant/truth"), self.publisher("plant/scan")
        self.odom, self.cmd = self.publisher("plant/odom"), self.publisher("base/cmd_vel")
        r = sc.params.rates
        self.every(r.truth_hz, self.tick)
        self.every(r.scan_hz, self.scan)
        self.every(r.odom_hz, self.odo)
        self.every(r.base_hz, self.command)

    def tick(self) -> None:
        t = self.clock.now()
        r_dg = self.sc.path.p(s_of(t))
        e = RIPPLE_A * (1.0 + math.sin(2 * math.pi * RIPPLE_HZ * t))
        r_g = r_dg + np.array([e, 0.0, 0.0])
        base = base_pose(t, self.sc)
        v_b = np.array([0.15, 0.02]) if t < T_PATH else np.zeros(2)
        q = np.array([0.3 * math.sin(0.2 * t), 0.4, -0.6, 0.1, 0.5, 0.0])
        clearance = 1.0 - 0.02 * t
        self.truth.put(Truth(t=t, base=base, v_b=v_b, r_g=r_g, q=q, clearance=clearance))
        self.count("truths")  # a health counter that grows
        self.counters.setdefault("quiet", 0)  # and one that stays zero
        self.log.setdefault("truth", []).append((t, *base, *v_b, *r_g, clearance, e))

    def scan(self) -> None:
        ranges = np.full(self.sc.params.plant.laser_rays, self.sc.params.plant.laser_range_max)
        ranges[::7] = 1.5
        self.scan_pub.put(Scan(angle_min=-math.pi, angle_step=2 * math.pi / len(ranges), ranges=ranges,
                               range_max=self.sc.params.plant.laser_range_max))

    def odo(self) -> None:
        b = base_pose(self.clock.now(), self.sc)
        self.odom.put(Odom(x=b[0] + 0.01, y=b[1], theta=b[2]))

    def command(self) -> None:
        self.cmd.put(CmdVel(vx=0.1, vy=0.0, omega=0.0))


@dataclass
class SyntheticRun:
    run_dir: Path
    scenario: Scenario
    truth: np.ndarray  #: rows t, base(3), v_b(2), r_g(3), clearance, e
    ref: np.ndarray  #: rows t, r_dg(3), s, C
    bridge: Node
    t_path: float = T_PATH
    t_end: float = T_END
    ripple_a: float = RIPPLE_A
    ripple_hz: float = RIPPLE_HZ
    c_zero: tuple[float, float] = C_ZERO
    mount_xy: tuple[float, float] = MOUNT_XY
    extra: dict = field(default_factory=dict)

    @property
    def rrd(self) -> Path:
        return self.run_dir / "telemetry.rrd"


def record_synthetic(run_dir: Path, arm_first: bool = True, t_end: float = T_END, **bridge_kw) -> SyntheticRun:
    """Run the synthetic stream through a TelemetryBridge saving ``run_dir/telemetry.rrd``."""
    from deploy.telemetry.bridge import Sink, TelemetryBridge, save_run_metadata

    sc = synthetic_scenario()
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    log: dict = {}
    arm, plant = FakeArm(clock, hub.view("arm"), sc, log), FakePlant(clock, hub.view("plant"), sc, log)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), sc, Sink(save=run_dir / "telemetry.rrd"), **bridge_kw)
    nodes = [arm, plant, bridge] if arm_first else [plant, arm, bridge]
    run_virtual(clock, nodes, t_end)
    for n in nodes:
        n.stop()
    save_run_metadata(run_dir, sc)
    return SyntheticRun(run_dir, sc, np.array(log["truth"]), np.array(log["ref"]), bridge, t_end=t_end)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> SyntheticRun:
    """One synthetic recording per test module (the reference published before the truth at each tick)."""
    with pytest.MonkeyPatch.context() as mp:
        _caches(mp, tmp_path_factory)
        return record_synthetic(tmp_path_factory.mktemp("synthetic"))


@pytest.fixture
def synthetic_sc() -> Scenario:
    """The scenario of the synthetic stream: paper.toml with a non-zero arm mount offset."""
    return synthetic_scenario()


@pytest.fixture
def recorder():
    """:func:`record_synthetic`, for tests that need a run of their own."""
    return record_synthetic
