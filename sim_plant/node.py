"""The plant node: the simulated robot on the bus (docs/design.md, "Bus" and "Safety behaviour").

Inputs, outputs and rates, in one place:

=====================  =========  ==================  ============================================
topic                  direction  rate                content
=====================  =========  ==================  ============================================
``arm/joint_torque``   in         1 kHz               tau [N m], js_seq, brake (message-triggered)
``base/cmd_vel``       in         2 Hz                vx, vy [m/s], omega [rad/s] (latest value)
``plant/joint_state``  out        ``Rates.plant_hz``  q [rad], dq [rad/s], braked, t = plant time
``plant/odom``         out        ``Rates.odom_hz``   noisy, drifting base pose and velocity, t = plant time
``plant/scan``         out        ``Rates.scan_hz``   360-degree laser ranges, base frame, t = plant time
``plant/truth``        out        ``Rates.truth_hz``  ground truth, t = plant time
``plant/health``       out        ``Rates.health_hz`` tasks + pseudo-tasks loop_latency,
                                                      torque_gap_raw, torque_gap_ontime; counters
=====================  =========  ==================  ============================================

Tick n of the step task (nominal clock time t0 + n dt) integrates the world from (n - 1) dt to
n dt with the latest torque, then publishes the joint state, so plant time equals the nominal
tick time. The step runs with ``catch_up=True``: after a stall the runner calls it back to back,
fixed steps, as the robot's time does not stop.

The plant is the robot, judged in its own time (docs/safety.md): every output carries the plant time of its
content (``t``; message stamps are clock time); a torque answering a joint state (``js_seq``) more than K plant
ticks old is refused (``torque_stale``), as is a base command to move computed from odometry older than
``Safety.odom_stale_s`` plus a base period of plant time (``cmd_stale``); refused commands feed no watchdog and
release no brakes, and the watchdog counts silence on every tick, the catch-up ticks included
(``sim_plant.watchdog``).
In a virtual run a task that shares a deadline with the step may run just before it and so report the
state of the previous tick (1 ms earlier): ``t`` says which.

``loop_latency``: time from publishing the joint state with seq N to receiving the first torque
command that answers it (js_seq = N), on this node's clock.

Sensor dropouts (fault injection, ``remanip fault``): on a wall clock, SIGUSR1 toggles the odometry
and SIGUSR2 the laser off and on; while off, the sensor publishes nothing (counted ``odom_withheld``,
``scan_withheld``) and everything else runs on: a stale sensor, not a stopped robot. SIGRTMIN toggles frozen
odometry: the values of that moment re-sent at 5 Hz with fresh stamps and seq (``odom_frozen_sent``).
"""

from __future__ import annotations

import math
import signal

import numpy as np

from common.bus import Bus
from common.clock import Clock
from common.messages import Health, JointState, JointTorque, Message, Odom, Scan, Truth
from common.node import Node
from common.scenario import Scenario
from common.stats import Histogram
from sim_plant.world import PlantWorld

RING = 1024  #: joint-state publish times remembered for the loop-latency measurement (power of 2)
DROPOUT_SIGNALS = {"odom": signal.SIGUSR1, "scan": signal.SIGUSR2}  #: toggle a sensor off / on (fault injection)
FREEZE_ODOM_SIGNAL = signal.SIGRTMIN  #: toggle frozen odometry: the last values re-sent, freshly stamped


def histogram_dict(h: Histogram) -> dict[str, object]:
    """A histogram as a health pseudo-task: summary [s] and raw bin counts (``common.stats.EDGES``)."""
    d: dict[str, object] = dict(h.summary())
    d["hist"] = list(h.counts)
    return d


class PlantNode(Node):
    """The simulated XR4000 + Puma 560; ``self.world`` is the simulation object."""

    name = "plant"

    def __init__(self, clock: Clock, bus: Bus, scenario: Scenario, q0: np.ndarray) -> None:
        rates = scenario.params.rates
        super().__init__(clock, bus, rates.health_hz)
        self.world = PlantWorld(scenario, q0)
        self.dt = self.world.dt
        self._js_pub = self.publisher("plant/joint_state")
        self._odom_pub = self.publisher("plant/odom")
        self._scan_pub = self.publisher("plant/scan")
        self._truth_pub = self.publisher("plant/truth")
        self._cmd = self.latest("base/cmd_vel")
        self._cmd_count = 0
        self.loop_latency = Histogram()  #: [s] joint_state seq N published -> torque with js_seq N received
        self._ring_seq = [-1] * RING
        self._ring_t = [0.0] * RING
        self._ring_js = [-1] * RING  #: the seq of each joint state remembered with its plant tick (never cleared)
        self._ring_k = [0] * RING  #: [ticks] world.k of that joint state
        self._n = 0  #: step ticks done
        self._t0: float | None = None  #: [s] clock time of tick 0
        self._virtual = clock.virtual
        self.every(rates.plant_hz, self.step, name="step", catch_up=True)
        self.every(rates.odom_hz, self.publish_odom, name="odom")
        self.every(rates.scan_hz, self.publish_scan, name="scan")
        self.every(rates.truth_hz, self.publish_truth, name="truth")
        # a torque answers each joint state: the slower tasks run after it, not across it (run_wall)
        self.on_message("arm/joint_torque", self._on_torque, name="joint_torque", period=1.0 / rates.plant_hz)
        self.withheld = dict.fromkeys(DROPOUT_SIGNALS, False)  #: sensors switched off by a dropout signal
        self.freeze_odom = False  #: re-send the odometry values of the moment this was set (FREEZE_ODOM_SIGNAL)
        self._frozen_odom: tuple[float, ...] | None = None
        if not self._virtual:
            self._dropout_signals()

    def _dropout_signals(self) -> None:
        try:
            for sensor, sig in DROPOUT_SIGNALS.items():
                signal.signal(sig, lambda *_a, s=sensor: self.withheld.__setitem__(s, not self.withheld[s]))
            signal.signal(FREEZE_ODOM_SIGNAL, lambda *_a: setattr(self, "freeze_odom", not self.freeze_odom))
        except ValueError:  # not the main thread: no dropout signals
            pass

    # ---- life cycle
    def start(self) -> None:
        self._t0 = self.clock.now()

    def stop(self) -> None:
        """Brakes on, base to rest, and a last joint state saying so."""
        with self.lock:
            self.world.hold()
            self._publish_joint_state()

    # ---- inputs
    def _on_torque(self, msg: Message) -> None:
        assert isinstance(msg, JointTorque)
        js = msg.js_seq
        i = js & (RING - 1)
        # [ticks] since the state it answers; a state not remembered (older than RING, or another plant's) is too old
        age = self.world.k - self._ring_k[i] if self._ring_js[i] == js else RING
        self.world.command_torque(msg.tau, msg.brake, age)
        if self._ring_seq[i] == js:
            self._ring_seq[i] = -1  # only the first answer counts
            self.loop_latency.add(self.clock.now() - self._ring_t[i])

    def _poll_cmd_vel(self) -> None:
        slot = self._cmd
        self._cmd_count = slot.count
        m = slot.value
        if m is not None:
            t_odom = m.t_odom  # type: ignore[attr-defined]
            self.world.command_base(m.vx, m.vy, m.omega, t_odom if t_odom >= 0.0 else None)  # type: ignore

    # ---- periodic tasks
    def step(self) -> None:
        """The 1 kHz tick: integrate one dt (from the second tick on), then publish the joint state."""
        n = self._n
        if self._t0 is None:
            self._t0 = self.clock.now()
        if n:
            lateness = 0.0 if self._virtual else self.clock.now() - (self._t0 + n * self.dt)
            self.world.step(lateness)
        self._n = n + 1
        if self._cmd.count != self._cmd_count:
            self._poll_cmd_vel()
        self._publish_joint_state()

    def _publish_joint_state(self) -> None:
        w = self.world
        arm = w.arm
        nxt = self._js_pub.seq + 1  # its seq: remembered before the put, which may deliver the answer at once
        j = nxt & (RING - 1)
        self._ring_js[j], self._ring_k[j] = nxt, w.k
        msg = self._js_pub.put(JointState(arm.q.copy(), arm.dq.copy(), arm.braked, w.t))
        seq = msg.seq  # type: ignore[attr-defined]
        i = seq & (RING - 1)
        self._ring_seq[i] = seq
        self._ring_t[i] = msg.stamp  # type: ignore[attr-defined]

    def publish_odom(self) -> None:
        if self.withheld["odom"]:
            self.count("odom_withheld")
            return
        values = tuple(self.world.odom())
        if self.freeze_odom:
            self._frozen_odom = self._frozen_odom or values
            values = self._frozen_odom
            self.count("odom_frozen_sent")
        else:
            self._frozen_odom = None
        self._odom_pub.put(Odom(*values, t=self.world.t))

    def publish_scan(self) -> None:
        if self.withheld["scan"]:
            self.count("scan_withheld")
            return
        laser = self.world.laser
        self._scan_pub.put(Scan(laser.angle_min, laser.angle_step, self.world.scan(), laser.range_max, self.world.t))

    def publish_truth(self) -> None:
        w = self.world
        tr = w.truth()
        self._truth_pub.put(Truth(t=tr.t, base=np.array(tr.base), v_b=np.array(tr.v_b), r_g=tr.r_g,
                                  q=w.arm.q.copy(), clearance=tr.clearance, contact=tr.contact,
                                  limit_hits=w.arm.limit_hits, braked=w.arm.braked,
                                  cmd_age=tr.t - w.base.t_cmd if w.base.t_cmd > -math.inf else -1.0))

    # ---- health
    def health(self) -> Health:
        with self.lock:
            h = super().health()
            wd = self.world.watchdog
            wd.flush()
            h.tasks["loop_latency"] = histogram_dict(self.loop_latency)
            h.tasks["torque_gap_raw"] = histogram_dict(wd.gap_raw)
            h.tasks["torque_gap_ontime"] = histogram_dict(wd.gap_ontime)
            h.counters.update(self.world.counters())
            return h
