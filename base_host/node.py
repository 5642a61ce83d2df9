"""BaseNode: the base process (the paper's Linux side), a thin shell round the base control laws.

One task at ``Rates.base_hz`` (2 Hz) reads the latest odometry, laser scan and gripper reference,
runs :func:`~base_host.behaviours.arm_coordination`, :func:`~base_host.behaviours.obstacle_avoidance`
on the nearest obstacle of :func:`~base_host.perception.perceive`, and
:func:`~base_host.arbitration.arbitrate`, and publishes ``base/cmd_vel``: world-frame (vx, vy) [m/s] and
the turn rate omega [rad/s] of :func:`~base_host.heading.heading_rate` (``BaseParams.heading_control``;
off, omega = 0: the paper commands translation only).

=========================  =========  ==========================================================
topic                      direction  use
=========================  =========  ==========================================================
``plant/odom``             in         base pose (x, y, theta): r_b and the scan's heading
``plant/scan``             in         obstacles (base frame, from the base centre)
``arm/gripper_ref``        in         r_dg and the arm's gripper estimate r_g (world)
``base/cmd_vel``           out        v_b, world frame; omega (0 without heading control)
``base/pose_est``          out        with ``[localisation] landmarks``: the laser-corrected pose (5 Hz)
=========================  =========  ==========================================================

``[localisation] landmarks``: :class:`~base_host.localisation.Localiser` fuses each scan with the
odometry and publishes ``base/pose_est`` at every odometry sample. The deliveries of ``plant/odom`` and
``plant/scan`` are only stored, in arrival order (on the transport thread, without the node lock: a fusion in
progress never holds up the link); the node's own task ``localise`` (``LOCALISE_PER_ODOM`` ticks per odometry
period) feeds them to the filter and publishes, and so does each step before it computes, so the 2 Hz law acts
on the estimate of the latest odometry it has (docs/reliability.md, finding 15). The arm coordination's r_b is
then the corrected pose (``common.pose_correction``; raw odometry while the correction is missing or stale, counted
``pose_est_raw``; a correction jumping more than the gate is refused, ``pose_est_refused``). The filter's own
counts appear as ``loc_<name>`` (``loc_coast``: scans without a landmark; ``loc_estimates_coast``:
estimates with none fused since the previous one, a silent laser included; ``loc_inbox_dropped``: inputs
pushed out of the full inbox unfused, a stalled node; ``loc_map_mismatch``: raises of the alarm that the laser
disagrees with the map, ``loc_map_mismatch_active``: 1 while it stands, base_host.localisation "Consistency").

A plant restart (odometry or a scan of another incarnation of the plant than the filter's, which the bus accepted as
its sender's restart): the new robot stands at the scenario's start pose and its odometry starts there again, so
the filter's pose and the correction belong to a world that is gone. Applied to the new odometry, the old
correction put the believed base 6 mm from where it stood for the first half second
(``tests/sim_plant/test_restart_closed_loop.py``). The localisation starts anew: a new filter at the start pose,
its counts carried on, and the drift terms b_s and b_theta carried over (the same wheels); a new correction (raw
odometry until its first estimate). Counted ``loc_plant_restart``. The arm does the same with its correction at
its own ``plant_restart``.

Frames: r_b = (x, y, 0) + Rz(theta) (mount_xy, 0) is the joint-1 axis at shoulder height and drives
the arm coordination, r_dgb = r_dg - r_b; with ``ArmParams.odometry_compensation`` (x, y, theta) is the pose the
arm's predictor gives between odometry samples (``common.estimator``), so arm and base act on the same estimate.
The obstacle field is evaluated at the base centre (the
laser's origin and the centre of the footprint the plant checks for contact), from the scan alone:
v_bo = field(-r_ob), so odometry drift never moves an obstacle relative to the base.

Safety (docs/design.md, "Safety behaviour"; every check with its time base: docs/safety.md); each case publishes
v_b = 0 and counts a reason: ``no_odom`` (none yet), ``odom_stale`` (older than Safety.odom_stale_s: the base's own
position is unknown), ``odom_frozen`` (fresh odometry whose pose has not changed for Safety.odom_frozen_s while this
node kept commanding motion: ``common.plausibility``), ``ref_stale`` (gripper reference missing or older than
Safety.ref_stale_s), ``scan_stale`` (scan missing or older than Safety.scan_stale_s), ``scan_<fault>``
(a malformed scan is a sensor fault, not free space) and ``nonfinite`` (never NaN to the actuator). A
well-formed scan without returns is free space. The odometry's and the scan's age is judged in plant time: the
lateness of their content (``t``) against this node's estimate of plant time (``common.clock.PlantTime``) is added
to their reception age, so a stale sample stamped fresh (the plant's catch-up burst after its own stall) gets no
credit. Each command carries the plant time of the odometry it was computed from (``CmdVel.t_odom``), by which the
plant refuses a command to move on stale odometry.

Path finished (``gripper_ref.done``): the behaviours keep running. The reference then stands still
at p(1), so the arm coordination brings the base into the dead zone, where its command is exactly
zero and the base rests; obstacle avoidance stays active meanwhile.

A safety stop keeps the boundary-following side (``self.side``): the hold ends by itself once the
obstacle no longer blocks the arm coordination. stop() publishes a zero CmdVel. Counters
``boundary`` (steps under the anti-deadlock rule) and ``boundary_entries`` (times it was entered)
show the rule at work in health; ``heading`` counts the steps the heading behaviour turned the base.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from base_host.arbitration import BOUNDARY, arbitrate
from base_host.behaviours import arm_coordination, obstacle_avoidance
from base_host.heading import heading_rate, reference_joint1
from base_host.landmarks import landmark_map
from base_host.localisation import Localiser
from base_host.perception import perceive
from common.bus import Bus, Slot
from common.clock import Clock, PlantTime
from common.estimator import predict_pose
from common.frames import base_position
from common.messages import CmdVel, GripperRef, Health, Odom, Scan
from common.node import Node
from common.plausibility import V_MOVING, FrozenPose
from common.pose_correction import Correction
from common.scenario import Scenario

ZERO2 = np.zeros(2)
#: the localisation task runs this many times per odometry period: an estimate goes out at most a quarter period
#: after its odometry sample on the wall clock; a power of two, so on a virtual clock its ticks fall exactly on the
#: plant's odometry ticks (t_k = k / rate in floating point) and the estimate goes out at the sample's own instant
LOCALISE_PER_ODOM = 4
INBOX_MAX = 64  #: localisation inputs held at most (4 s of scans and odometry): a stalled node cannot grow without end


class BaseStep(NamedTuple):
    """One step of the base loop, kept as ``BaseNode.last`` for inspection and tests."""

    t: float  #: [s] clock time of the step
    v_b: np.ndarray  #: (2,) [m/s] command published
    reason: str = ""  #: why the command was forced to zero ("" when the behaviours ran)
    rule: str = ""  #: arbitration rule that fired (sum, bounded, boundary)
    r_dgb: np.ndarray | None = None  #: (3,) [m]
    v_ba: np.ndarray | None = None  #: (2,) [m/s]
    v_bo: np.ndarray | None = None  #: (2,) [m/s]
    d_obstacle: float = math.inf  #: [m] nearest obstacle point from the base centre
    omega: float = 0.0  #: [rad/s] turn rate published (heading behaviour)
    q1_ref: float | None = None  #: [rad] joint-1 angle the reference needs (base_host.heading.reference_joint1)


class BaseNode(Node):
    """The base controller node: ``BaseNode(clock, bus, scenario)``, name ``base``."""

    name = "base"
    INPUTS = ("plant/odom", "plant/scan", "arm/gripper_ref")
    OUTPUTS = ("base/cmd_vel", "base/pose_est")

    def __init__(self, clock: Clock, bus: Bus, scenario: Scenario) -> None:
        p = scenario.params
        super().__init__(clock, bus, health_hz=p.rates.health_hz)
        self.P, self.B, self.safety = p.paper, p.base, p.safety
        self.mount_xy, self.mount_yaw = p.plant.mount_xy, p.plant.mount_yaw
        self.predict = p.arm.odometry_compensation  #: r_b between odometry samples as the arm predicts it
        self._odom = self.latest("plant/odom")
        self._scan = self.latest("plant/scan")
        self._ref = self.latest("arm/gripper_ref")
        self._cmd = self.publisher("base/cmd_vel")
        # judged at the 2 Hz steps: half a period of slack, or a step a hair early by jitter costs a whole period
        self._frozen = FrozenPose(self.safety.odom_frozen_s - 0.5 / p.rates.base_hz, self.safety.odom_frozen_retry_s)
        self._v_cmd = 0.0  #: [m/s] speed of the last command sent: the evidence that the base should move
        self.plant_time = PlantTime()  #: this node's estimate of plant time, from the odometry's and scans' t
        self._t_odom = -1.0  #: [s] plant time of the odometry the last command was computed from (-1: none)
        self.side = 0  #: boundary-following side handed from one arbitration to the next (0: none)
        self.last: BaseStep | None = None
        self.every(p.rates.base_hz, self.step, name="step")
        L = p.localisation
        self.loc: Localiser | None = None  #: the laser localisation (``[localisation] landmarks``)
        self.correction = Correction(L.stale_s, L.jump_m, L.jump_rad, L.start_search)
        self._inbox: deque[Odom | Scan] = deque()  #: scans and odometry for the localisation, in arrival order
        self._loc_inc: int | None = None  #: the plant incarnation the filter's inputs are from (None: none yet)
        self.inbox_dropped = 0  #: inputs the full inbox pushed out unfused (``loc_inbox_dropped``)
        if L.landmarks:
            self.loc = Localiser(landmark_map(scenario.obstacles), L, self.B.range_min, self.safety.odom_stale_s)
            self._pose_pub = self.publisher("base/pose_est")
            self.bus.subscribe("plant/scan", self._receive)
            self.bus.subscribe("plant/odom", self._receive)
            self.every(LOCALISE_PER_ODOM * p.rates.odom_hz, self.localise, name="localise")

    # ---- the laser localisation
    def _receive(self, msg: Odom | Scan) -> None:
        """A scan or an odometry sample for the localisation: stored, nothing else (on the transport thread, without
        the node lock, so a fusion in progress never holds up the link's deliveries)."""
        inbox = self._inbox
        if len(inbox) >= INBOX_MAX:
            inbox.popleft()
            self.inbox_dropped += 1
        inbox.append(msg)

    def localise(self) -> None:
        """Feed the localisation the scans and odometry received since the last call, in arrival order, and publish
        the estimate of each odometry sample (``base/pose_est``), which also becomes this node's correction."""
        loc, inbox = self.loc, self._inbox
        if loc is None:
            return
        while inbox:
            msg = inbox.popleft()
            inc = msg.inc
            if self._loc_inc is None:
                self._loc_inc = inc
            elif inc != self._loc_inc:  # the plant restarted (module docstring): its old world is gone (the bus has
                # judged the stream: what arrives here is accepted, a late copy of an old incarnation never does)
                self._loc_inc = inc
                loc = self.loc = loc.restarted()
                self.correction.reset()
                self.count("loc_plant_restart")
            if isinstance(msg, Scan):
                loc.scan(msg, msg.stamp)
                continue
            assert isinstance(msg, Odom)
            est = loc.odometry((msg.x, msg.y, msg.theta), msg.stamp)
            if est is None:
                continue
            if not self.correction.offer(est, self.clock.now()):
                self.count("pose_est_refused")
            self._pose_pub.put(est)

    # ---- the periodic task
    def step(self) -> None:
        """Compute and publish one base command (after :meth:`localise`: on the estimate of the latest odometry)."""
        self.localise()
        st = self.compute(self.clock.now())
        if st.reason:
            self.count(st.reason)
        self.last = st
        self._v_cmd = math.hypot(float(st.v_b[0]), float(st.v_b[1]))
        self._cmd.put(CmdVel(vx=float(st.v_b[0]), vy=float(st.v_b[1]), omega=st.omega, t_odom=self._t_odom))

    def compute(self, now: float) -> BaseStep:
        """The command at time ``now`` [s] from the latest inputs (updates the boundary side)."""
        odom, ref, scan = self._odom.value, self._ref.value, self._scan.value
        sf = self.safety
        if not isinstance(odom, Odom):
            return BaseStep(now, ZERO2, "no_odom")
        self._t_odom = odom.t
        if self._age(self._odom, now) > sf.odom_stale_s:
            return BaseStep(now, ZERO2, "odom_stale")
        if self._frozen.update(now, (odom.x, odom.y, odom.theta), self._v_cmd >= V_MOVING):
            return BaseStep(now, ZERO2, "odom_frozen")
        if not isinstance(ref, GripperRef) or self._ref.age(now) > sf.ref_stale_s:
            return BaseStep(now, ZERO2, "ref_stale")
        if not isinstance(scan, Scan) or self._age(self._scan, now) > sf.scan_stale_s:
            return BaseStep(now, ZERO2, "scan_stale")
        seen = perceive(scan, (odom.x, odom.y, odom.theta), self.B)
        if seen.fault:
            return BaseStep(now, ZERO2, f"scan_{seen.fault}")
        pose = self._pose(odom, now)
        r_b = base_position(pose, self.mount_xy)
        r_dgb = np.asarray(ref.r_dg, dtype=float) - r_b
        v_ba = arm_coordination(r_dgb, self.P)
        v_bo = obstacle_avoidance(ZERO2, seen.r_ob, self.P)  # base centre at the origin, obstacle at r_ob
        arb = arbitrate(v_ba, v_bo, self.P, self.B, self.side)
        q1_ref, omega = None, 0.0
        if self.B.heading_control:
            q1_ref = reference_joint1(r_dgb, np.asarray(ref.r_g, dtype=float) - r_b, pose[2], self.mount_yaw)
            omega = heading_rate(q1_ref, self.B)
            if omega != 0.0:
                self.count("heading")
        if not np.all(np.isfinite(arb.v_b)) or not math.isfinite(omega):
            self.side = 0
            return BaseStep(now, ZERO2, "nonfinite", arb.rule, r_dgb, v_ba, v_bo, seen.d)
        if arb.rule == BOUNDARY:
            self.count("boundary")
            if self.side == 0:
                self.count("boundary_entries")
        self.side = arb.side
        return BaseStep(now, arb.v_b, "", arb.rule, r_dgb, v_ba, v_bo, seen.d, omega, q1_ref)

    def _age(self, slot: Slot, now: float) -> float:
        """[s] age of the latest odometry or scan at ``now``: since its reception, plus its content's lateness in plant
        time (observed here, so the estimate of plant time learns from every sample this node looks at)."""
        msg = slot.value
        assert isinstance(msg, (Odom, Scan))
        return slot.age(now) + self.plant_time.late(slot.t_rx, msg.t)

    def _pose(self, odom: Odom, now: float) -> tuple[float, float, float]:
        """The base pose (x, y, theta) [m, m, rad] for the arm coordination and the heading law: the last odometry,
        or with ``ArmParams.odometry_compensation`` the pose the arm's predictor gives at ``now``
        (common.estimator), so both act on the same estimate; with the laser correction applied on top."""
        pose = (odom.x, odom.y, odom.theta)
        if self.predict:
            pose = predict_pose(pose, (odom.vx, odom.vy, odom.omega), self._odom.age(now), self.safety.odom_stale_s)
        if self.loc is not None:
            if self.correction.raw(now):
                self.count("pose_est_raw")
            pose = self.correction.apply(pose, now)
        return pose

    # ---- life cycle
    def health(self) -> Health:
        h = super().health()
        if self.loc is not None:
            h.counters.update({f"loc_{k}": v for k, v in self.loc.counts.items()})
            h.counters["loc_inbox_dropped"] = self.inbox_dropped
            h.counters["loc_map_mismatch_active"] = int(self.loc.mismatch)  # the alarm now (0 / 1): summary, viewer
        return h

    def stop(self) -> None:
        """Final safe command: zero velocity."""
        self._cmd.put(CmdVel(vx=0.0, vy=0.0, omega=0.0))
