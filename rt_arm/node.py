"""ArmNode: the real-time arm process (docs/method.md, "The real system's split"; docs/design.md, "Rates and loops").

Declared interface (one place, for docs/ and ``--help``):

=====================  ==========  ============================================================
topic                  direction   use
=====================  ==========  ============================================================
plant/joint_state      in          q, dq for the PID (1 kHz) and the gripper estimate r_g
plant/odom             in          base pose (x, y, theta) -> r_b and the shoulder frame (5 Hz)
base/pose_est          in          with ``[localisation] landmarks``: the laser correction of the odometry (5 Hz)
arm/joint_torque       out         tau [N m], js_seq answered, brake request (1 kHz)
arm/gripper_ref        out         r_dg, s, C, r_g and r_b estimates, done (65 Hz)
arm/health             out         task lateness / execution statistics, counters (1 Hz)
=====================  ==========  ============================================================

Tasks: the joint PID (``ArmParams.pid_trigger``) and the Cartesian step at ``Rates.cart_hz``:

    odom -> r_b, theta;  r_dg = p(s);  r_dgb = r_dg - r_b;  C = C(r_dgb)
    r_gb <- r_gb + gamma (r_dgb - r_gb)  -> shoulder frame -> IK -> joint set-points for the PID
    s <- virtual vehicle(s, C, ||r_dg - r_g,est||)

Which r_b the update uses. The node keeps the commanded gripper r_g,cmd in the world and forms both
r_gb[k] = r_g,cmd[k] - r_b[k] and r_dgb[k] = r_dg[k] - r_b[k] from the *latest* odometry r_b[k], so the
paper's base-frame law is the world-frame law r_g,cmd[k+1] = r_g,cmd[k] + gamma (r_dg[k] - r_g,cmd[k]) and
the command sent to the arm is r_g,cmd[k+1] - r_b[k]. Between 5 Hz odometry samples the arm believes the
base has not moved; each new sample shifts the base-frame command at once by the base's motion over the last
0.2 s: the steps in the position error, and the 5 Hz peak of its spectrum, that the paper reports. (Carrying
r_gb over from the previous step in the base frame instead would low-pass those steps through gamma.)

PID trigger. ``"joint_state"`` (default): the PID runs on every joint_state as it arrives, so the
torque answers exactly that state (its js_seq) with the least plant -> arm -> plant latency, and two
1 kHz clocks in two processes never beat against each other (with ``"clock"``, a tick that finds no new
state sends nothing and the plant applies the previous torque for one more step). ``"clock"``: a periodic
1 kHz task reading the latest joint state, the loop docs/design.md names; it is what a servo with its own timer
does. Both use the fixed period 1 / Rates.pid_hz for the integral.

Safety (docs/design.md, "Safety behaviour"; every check with its time base: docs/safety.md). Input silence is
measured over this node's own on-time Cartesian ticks: time spent stalled itself (a tick later than its period plus
``Safety.ontime_tolerance_s``) is not blamed on the sender. And an input's age is judged in plant time: its content's
lateness against this node's estimate of plant time (``common.clock.PlantTime``, from the joint states' ``t``) is
added, so a stale state stamped fresh (the plant's catch-up burst after its own stall) gets no credit.

- before the first joint_state: brake requests (tau = 0, brake = True) at the Cartesian rate, no torques;
- odometry older than ``Safety.odom_stale_s`` (or none yet): C = 0, s and the commanded gripper frozen:
  the arm holds its pose (no gripper_ref before the first odometry); the same for fresh odometry whose pose
  has not changed for ``Safety.odom_frozen_s`` while its own velocity says the base moves (``odom_frozen``,
  ``common.plausibility``);
- joint state older than ``Safety.joint_state_stale_s``: hold: C = 0, set-points kept, no new torque
  (the plant keeps the last one; its own 50 ms watchdog brakes); older than ``ArmParams.js_brake_s``:
  brake requests at the Cartesian rate until joint states return, then the PID resumes on the kept
  set-points (the integral is frozen while the plant reports its brakes engaged);
- a joint state whose content arrives more than ``Safety.torque_age_max_s`` later than the quickest seen (the
  backlog queued while this process was frozen, the plant's catch-up burst) is not answered, counted as
  ``joint_state_late``: the plant would refuse the answer;
- a (re)started arm takes the path up where its gripper stands: at its first step with a pose, s is the point of
  the path nearest the measured gripper on the first stretch within ``RESUME_TOL`` (``Path.resume_at``; 0 for a
  gripper put at p(0), or far from the path), counted ``resumed`` when > 0: a restart does not start over behind a
  base that has moved on (a reference left behind the base is where joint 1's limits keep the arm from
  reaching, and the IK would refuse it at 65 Hz for good);
- so does the arm when the *plant* restarts (a joint state of a newer incarnation of its sender, ``plant_restart``):
  the robot is back at its start pose, its gripper near p(0), and the reference it held stands metres away
  (kept, it would leave the base crawling towards it and the IK refusing for seconds). The restart is taken at the
  first joint state of the new incarnation, before the PID answers it: set-points = measured q, and the PID's
  integral starts at the gravity torque there less the feed-forward (``JointPID.reset``), so the first torque, the
  one that releases the new robot's brakes, holds it still. The old robot's set-points (up to 2 rad away in joint 1
  once the base has turned) and integral would drive it at saturated torques until the next Cartesian step;
- resuming to track after the brakes, and once after the IK has refused the command for ``RESEED_AFTER_S``
  (the base pose jumped, e.g. a restarted plant is back at its start pose), the command restarts from the
  measured pose (set-points = measured q), counted as ``reseed``; refused for ``BLOCKED_AFTER_S``, the arm is
  blocked: C = 0 until the IK answers again, counted ``ik_blocked`` (episodes) and ``ik_blocked_steps``
  (``rt_arm.ik_block``).
- ``stop()``: a final JointTorque with brake = True and zero torque.

The tracking controller (each an ``[arm]`` switch, on by default, off in ``paper.toml``; docs/experiment.md):

- ``odometry_compensation``: the base pose is predicted between odometry samples (``common.estimator``), each new
  sample's innovation blended in over ``odom_blend_s``;
- ``feedforward``: s[k+1] comes first (the virtual vehicle needs only the measured gripper), and the gripper law
  adds the reference's own step r_dg[k+1] - r_dg[k] (``rt_arm.gripper.gripper_update``); the command goes to the
  shoulder frame at the base pose predicted for t + 1/cart_hz, when it is reached;
- ``joint_ff``: the PID follows the set-points as a ramp over each Cartesian period with its velocity fed forward
  (``rt_arm.pid.SetPointRamp``) instead of a 65 Hz staircase.

``[localisation] landmarks``: the base pose is the odometry (predicted as above) corrected by the
base's laser localisation (``base/pose_est``, ``common.pose_correction``): gripper law, C and the gripper
estimate all use it. Missing or stale corrections: the raw odometry, counted per Cartesian step
``pose_est_raw``; a correction jumping more than the gate: refused, ``pose_est_refused``.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from common.bus import Bus
from common.clock import Clock, PlantTime
from common.estimator import PosePredictor
from common.frames import base_position, base_to_world, rotate_to_base
from common.messages import GripperRef, Health, JointState, JointTorque, Odom, PoseEst
from common.node import Node
from common.plausibility import V_MOVING, FrozenPose
from common.pose_correction import Correction
from common.puma560 import gravity, wrist_centre
from common.scenario import Scenario
from rt_arm.freshness import Freshness, OwnStalls
from rt_arm.gripper import (
    CLAMPED,
    OK,
    coordination_factor,
    gripper_update,
    joint_setpoints,
    virtual_vehicle,
)
from rt_arm.ik_block import BLOCKED_AFTER_S, RESEED_AFTER_S, IkBlock
from rt_arm.pid import JointPID, SetPointRamp

_ZERO6 = (0.0,) * 6


class Mode(StrEnum):
    """The arm's modes, picked at every Cartesian step by :meth:`ArmNode._gate` (module docstring, "Safety")."""

    WAIT = "wait"  #: no joint state (or none answered) yet: brake requests; the mode is not changed
    BRAKE = "brake"  #: joint state silent over ArmParams.js_brake_s: brake requests
    HOLD_JOINT_STATE = "hold_joint_state"  #: joint state older than Safety.joint_state_stale_s: C = 0, hold
    WAIT_ODOM = "wait_odom"  #: no odometry yet: nothing sent; the mode is not changed
    HOLD_ODOM = "hold_odom"  #: odometry older than Safety.odom_stale_s: C = 0, hold
    HOLD_FROZEN_ODOM = "hold_frozen_odom"  #: fresh odometry whose pose does not move while the base does: hold
    RUN = "run"  #: the Cartesian law


#: the counter of each mode's entry ("" none)
ENTRY_REASON = {Mode.WAIT: "", Mode.BRAKE: "joint_state_lost", Mode.HOLD_JOINT_STATE: "joint_state_stale",
                Mode.WAIT_ODOM: "", Mode.HOLD_ODOM: "odom_stale", Mode.HOLD_FROZEN_ODOM: "odom_frozen", Mode.RUN: ""}
#: [m] a (re)started arm whose gripper is this near the path takes it up there (Path.resume_at), else at s = 0;
#: about the gripper's own lag behind a reference recovering from a wait (up to about 0.19 m)
RESUME_TOL = 0.25


class ArmNode(Node):
    """The arm: joint PID, virtual vehicle, gripper update and IK (see the module docstring)."""

    name = "arm"

    def __init__(self, clock: Clock, bus: Bus, scenario: Scenario) -> None:
        prm = scenario.params
        super().__init__(clock, bus, health_hz=prm.rates.health_hz)
        self.scenario = scenario
        self.path = scenario.path
        self.P, self.arm, self.safety, self.plant_p = prm.paper, prm.arm, prm.safety, prm.plant
        self.dt_cart = 1.0 / prm.rates.cart_hz
        self.wrap = scenario.repeat and scenario.path.closed
        self.pid = JointPID.from_params(prm.arm, prm.plant, prm.rates.pid_hz)
        self.js = self.latest("plant/joint_state")
        self.odom = self.latest("plant/odom")
        self.stalls = OwnStalls()  #: this node's own lateness beyond tolerance (not blamed on its inputs)
        #: this node's estimate of plant time, from the joint states' t (their lateness; docs/safety.md)
        self.plant_time = PlantTime()
        self._js_fresh = Freshness(self.js, self.stalls, self.plant_time)
        self._odom_fresh = Freshness(self.odom, self.stalls, self.plant_time)
        self._frozen = FrozenPose(self.safety.odom_frozen_s, self.safety.odom_frozen_retry_s)
        #: the base pose between odometry samples (ArmParams.odometry_compensation and odom_blend_s)
        self._predictor = PosePredictor(self.safety.odom_stale_s, self.arm.odom_blend_s)
        self._odom_seen = 0  # slot.count of the last odometry given to the predictor
        self.pub_tau = self.publisher("arm/joint_torque")
        self.pub_ref = self.publisher("arm/gripper_ref")
        # state
        self.s = 0.0  #: [-] path parameter
        self.C = 0.0  #: [-] coordination factor of the last Cartesian step
        self.r_g_cmd: np.ndarray | None = None  #: [m] commanded wrist centre r_g,cmd, world frame
        self.q_set: list[float] | None = None  #: [rad] joint set-points of the PID
        self.tau_ff: list[float] | None = None  #: [N m] gravity feed-forward at q_set
        gravity(np.zeros(6))  # loads Pinocchio and builds the model here, not in a 1 kHz answer (ff, plant restart)
        #: the PID's set-points between Cartesian steps (``ArmParams.joint_ff``; None: q_set as a 65 Hz staircase)
        self.ramp = SetPointRamp(self.dt_cart) if self.arm.joint_ff else None
        self.e_norm = 0.0  #: [m] ||r_dg - r_g,est|| of the last Cartesian step
        self.mode = Mode.WAIT  #: the mode of the last Cartesian step that changed it (:meth:`_gate`)
        self._last_js_seq = 0
        self._pid_seen = 0  # slot.count of the last joint state the PID answered
        self._t_cart: float | None = None
        self.ik_block = IkBlock(RESEED_AFTER_S, BLOCKED_AFTER_S)  #: the IK's refusal episode (reseed, ik_blocked)
        self._taken_up = False  #: whether s was taken up from the measured gripper (the first step with a pose)
        self._js_restarts = 0  #: restarted joint-state senders taken up so far (the bus's ``Slot.restarts``)
        if self.arm.pid_trigger == "clock":
            self.every(prm.rates.pid_hz, self.pid_tick, name="pid")
        else:
            # the joint states come at pid_hz: the Cartesian step runs after an answer, not across one (run_wall)
            self.on_message("plant/joint_state", self.on_joint_state, name="pid", period=1.0 / prm.rates.pid_hz)
        self.every(prm.rates.cart_hz, self.cart_step, name="cart")
        L = prm.localisation
        #: the laser correction of the odometry (``[localisation] landmarks``; None: raw odometry)
        self.correction = Correction(L.stale_s, L.jump_m, L.jump_rad, L.start_search) if L.landmarks else None
        if self.correction is not None:
            self.on_message("base/pose_est", self._on_pose_est, name="pose_est")

    def _on_pose_est(self, msg: PoseEst) -> None:
        assert self.correction is not None
        if not self.correction.offer(msg, self.clock.now()):
            self.count("pose_est_refused")

    # ---------------------------------------------------------------- 1 kHz: the joint PID
    def on_joint_state(self, msg: JointState) -> None:
        self._pid(msg)

    def pid_tick(self) -> None:
        slot = self.js
        if slot.count == self._pid_seen:
            return  # no new state since the last tick: the plant keeps the last torque
        self._pid_seen = slot.count
        self._pid(slot.value)  # type: ignore[arg-type]

    def _pid(self, msg: JointState) -> None:
        q, dq = msg.q.tolist(), msg.dq.tolist()
        if not math.isfinite(sum(q) + sum(dq)):
            self.count("joint_state_nonfinite")
            return
        if self.plant_time.late(self.js.t_rx, msg.t) > self.safety.torque_age_max_s:
            # its content is older than the plant accepts an answer to (a backlog queued while this process
            # stalled, the plant's catch-up burst after its own): not answered (docs/safety.md)
            self.count("joint_state_late")
            return
        self._plant_restart(msg)  # a new robot: its first answer must not be the old robot's command
        self._last_js_seq = msg.seq
        if self.q_set is None:
            self.q_set = q  # the first command holds the measured pose
            self._update_ff()
        if self.ramp is None:
            tau = self.pid.step(self.q_set, q, dq, self.tau_ff, integrate=not msg.braked)
        else:
            q_ref, dq_ref = self.ramp.at(self.clock.now())
            tau = self.pid.step(q_ref, q, dq, self.tau_ff, integrate=not msg.braked, dq_set=dq_ref)
        self.pub_tau.put(JointTorque(np.array(tau), msg.seq, False))  # (tau, js_seq, brake): positional, 1 kHz

    def _update_ff(self, t: float | None = None) -> None:
        """After a new q_set: the gravity feed-forward, and the set-point ramp (from ``t`` [s]; None: no ramp)."""
        if self.arm.gravity_ff and self.q_set is not None:
            self.tau_ff = gravity(np.array(self.q_set)).tolist()
        if self.ramp is not None and self.q_set is not None:
            if t is None:
                self.ramp.hold(self.q_set)
            else:
                self.ramp.move(self.q_set, t)

    # ---------------------------------------------------------------- 65 Hz: the Cartesian step
    def _own_stall(self, now: float) -> None:
        if self._t_cart is not None:
            excess = now - self._t_cart - self.dt_cart - self.safety.ontime_tolerance_s
            if excess > 0.0:
                self.stalls.add(now, excess)
                self.count("own_stall")
        self._t_cart = now

    def cart_step(self) -> None:
        """One Cartesian tick: the gate picks the mode (:meth:`_gate`), the mode's method acts (:data:`Mode`)."""
        now = self.clock.now()
        self._own_stall(now)
        js: JointState | None = self.js.value  # type: ignore[assignment]
        mode = self._gate(js, now)
        if mode is Mode.WAIT:
            self.count("wait_joint_state")  # Cartesian ticks spent waiting for the first joint state
            self._brake()
            return
        assert js is not None
        self._plant_restart(js)
        if mode is Mode.WAIT_ODOM:
            self.count("waiting_odom")  # no mode change: the first odometry decides
            return
        was = self.mode
        self._enter(mode)
        if mode is Mode.BRAKE:
            self._brake()
        elif mode is Mode.RUN:
            self._run(js, now, resumed=was is Mode.BRAKE)
        else:  # the three holds
            self.C = 0.0
            self._publish_ref(js)

    def _gate(self, js: JointState | None, now: float) -> Mode:
        """The mode of this Cartesian step: the first of these that applies (module docstring, "Safety")."""
        if js is None or self.q_set is None:
            return Mode.WAIT
        js_age = self._js_fresh.age(now)
        if js_age > self.arm.js_brake_s:
            return Mode.BRAKE
        if js_age > self.safety.joint_state_stale_s:
            return Mode.HOLD_JOINT_STATE
        odom: Odom | None = self.odom.value  # type: ignore[assignment]
        if odom is None:
            return Mode.WAIT_ODOM
        if self._odom_fresh.age(now) > self.safety.odom_stale_s:
            return Mode.HOLD_ODOM
        if self._frozen.update(now, (odom.x, odom.y, odom.theta), math.hypot(odom.vx, odom.vy) >= V_MOVING):
            return Mode.HOLD_FROZEN_ODOM
        return Mode.RUN

    def _run(self, js: JointState, now: float, resumed: bool) -> None:
        """Mode RUN: the Cartesian law (:meth:`_law`) on the latest odometry, then the IK (:meth:`_command`)."""
        if resumed:
            self.ik_block.reset()
            self._reseed(js)  # resuming after the brakes: from where the arm is, not where it was told to be
        if self.correction is not None and self.correction.raw(now):
            self.count("pose_est_raw")
        odom: Odom = self.odom.value  # type: ignore[assignment]
        pose = self._base_pose(odom, now)
        pp = self.plant_p
        r_g = base_to_world(wrist_centre(js.q), pose, pp.mount_xy, pp.mount_yaw)  #: the arm's gripper estimate
        if not self._taken_up:  # the first step with a pose: where on the path the gripper stands (restart)
            self._taken_up = True
            self.s = self.path.resume_at(r_g, RESUME_TOL)
            if self.s > 0.0:
                self.count("resumed")
        if self.r_g_cmd is None:  # the first command is the measured pose: no jump
            self.r_g_cmd = base_to_world(wrist_centre(self.q_set), pose, pp.mount_xy, pp.mount_yaw)
        s_used, r_dg, r_b = self.s, self.path.p(self.s), base_position(pose, pp.mount_xy)
        r_gb, pose_cmd = self._law(r_dg, r_b, r_g, odom, pose, now)
        self._command(js, rotate_to_base(r_gb, pose_cmd[2], pp.mount_yaw), pose_cmd, now)
        done = s_used >= 1.0
        if self.wrap and self.s >= 1.0:
            self.s -= 1.0
            self.count("laps")
        self.pub_ref.put(GripperRef(r_dg=r_dg, s=s_used, C=self.C, r_g=r_g, r_b=r_b, done=done and not self.wrap,
                                    t_plant=js.stamp))

    def _law(self, r_dg: np.ndarray, r_b: np.ndarray, r_g: np.ndarray, odom: Odom,
             pose: tuple[float, float, float], now: float) -> tuple[np.ndarray, tuple[float, float, float]]:
        """The paper's Cartesian law, in one place (module docstring): C = C(r_dgb); s <- virtual vehicle(s, C,
        ||r_dg - r_g,est||); r_gb <- r_gb + gamma (r_dgb - r_gb) (+ r_dg[k+1] - r_dg[k] with ``feedforward``).
        Returns the commanded r_gb [m] and the base pose it is meant for (the predicted one with ``feedforward``)."""
        pp = self.plant_p
        r_dgb = r_dg - r_b
        self.C = 0.0 if self.ik_block.blocked else coordination_factor(r_dgb, self.P)  # blocked: the reference waits
        # virtual vehicle on the arm's own error estimate (it needs nothing of this step's command: s[k+1] is
        # known before the command is formed, which the reference feed-forward uses)
        self.e_norm = float(np.linalg.norm(r_dg - r_g))
        self.s = virtual_vehicle(self.s, self.C, self.e_norm, self.path, self.P, self.dt_cart)
        assert self.r_g_cmd is not None
        # gripper update relative to the latest r_b (see the module docstring) -> shoulder frame -> IK
        if not self.arm.feedforward:
            return gripper_update(self.r_g_cmd - r_b, r_dgb, self.P.gamma), pose
        # r_dg[k+1] - r_dg[k], and the base where it will be when the command is reached
        r_gb = gripper_update(self.r_g_cmd - r_b, r_dgb, self.P.gamma, self.path.p(self.s) - r_dg)
        pose_cmd = self._base_pose(odom, now + self.dt_cart)
        return r_gb + r_b - base_position(pose_cmd, pp.mount_xy), pose_cmd

    def _command(self, js: JointState, target: np.ndarray, pose_cmd: tuple[float, float, float], now: float) -> None:
        """The IK of the shoulder-frame ``target`` [m]: new set-points, or the refusal's consequences
        (``rt_arm.ik_block``: reseed, then blocked with C = 0)."""
        pp = self.plant_p
        sp = joint_setpoints(target, self.q_set, self.arm.max_joint_step, self.arm.ws_margin)
        if sp.status != OK:
            self.count(f"ik_{sp.status}")
        v = self.ik_block.update(sp.status not in (OK, CLAMPED), self.dt_cart)
        if sp.status in (OK, CLAMPED):
            self.r_g_cmd = base_to_world(sp.p, pose_cmd, pp.mount_xy, pp.mount_yaw)
            self.q_set = sp.q
            self._update_ff(now)
        elif v.reseed:
            self._reseed(js)  # e.g. the base pose jumped (plant restarted): the old command is out of reach
        if v.blocked:  # the IK cannot follow the reference: it waits (C = 0; from the next step's s on)
            self.C = 0.0
            self.count("ik_blocked_steps")
            if v.entered:
                self.count("ik_blocked")

    def _plant_restart(self, js: JointState) -> None:
        """A joint state from a newer incarnation of a sender already heard (the bus's judgement, ``Slot.restarts``):
        the robot was restarted (at its start pose): the path is taken up anew where the gripper stands (as by a
        restarted arm), the command restarts from the measured pose, and the PID's integral from the torque that
        holds the arm there (:meth:`_hold`); the laser localisation's correction, the old robot's odometry drift,
        is dropped (raw odometry until the base's new filter sends one); counted ``plant_restart``. Checked at every
        joint state the PID answers (the first of a new robot is answered from its own pose) and at every Cartesian
        step."""
        restarts = self.js.restarts
        if restarts == self._js_restarts:
            return
        self._js_restarts = restarts
        self.count("plant_restart")
        if self.correction is not None:  # the old robot's drift correction: of a world that is gone
            self.correction.reset()
        self._taken_up = False
        self.ik_block.reset()
        self._reseed(js)
        self._hold(js.q)

    def _hold(self, q: np.ndarray) -> None:
        """Start the PID's integral at g(q) - tau_ff [N m], the gravity torque at the measured pose ``q`` [rad] less
        the feed-forward already given (with ``gravity_ff``, g(q_set) = g(q): then 0): on a zero error the next
        torque is g(q), which holds the arm still (``JointPID.reset``). The integral the old robot built up held
        another pose, with another load."""
        ff = self.tau_ff if self.tau_ff is not None else _ZERO6
        self.pid.reset(hold=[g - f for g, f in zip(gravity(q).tolist(), ff)])

    def _reseed(self, js: JointState) -> None:
        """Restart the Cartesian command from the measured pose: set-points = measured q, r_g,cmd from them."""
        self.q_set = js.q.tolist()
        self.r_g_cmd = None
        self._update_ff()
        self.count("reseed")

    def _enter(self, mode: Mode) -> None:
        """Switch to ``mode``, counting the entry under its reason (:data:`ENTRY_REASON`)."""
        if self.mode is not mode:
            self.mode = mode
            if ENTRY_REASON[mode]:
                self.count(ENTRY_REASON[mode])

    def _base_pose(self, odom: Odom, now: float) -> tuple[float, float, float]:
        """(x, y, theta) of the base: the last odometry, extrapolated when ``odometry_compensation``, corrected
        by the laser localisation when ``[localisation] landmarks``."""
        pose = (odom.x, odom.y, odom.theta)
        if self.arm.odometry_compensation:
            if self.odom.count != self._odom_seen:  # a new sample: taken at this step (the clock's now)
                self._odom_seen = self.odom.count
                self._predictor.add(pose, (odom.vx, odom.vy, odom.omega), self.odom.t_rx, self.clock.now())
            pose = self._predictor.at(now)
        return pose if self.correction is None else self.correction.apply(pose, now)

    def _publish_ref(self, js: JointState) -> None:
        """gripper_ref while holding (C = 0), from the last odometry if there is one; none before the path is
        taken up (a (re)started arm does not know its s yet: a reference at s = 0 would tell the base the
        gripper's reference is at p(0), wherever the gripper stands)."""
        odom: Odom | None = self.odom.value  # type: ignore[assignment]
        if odom is None or not self._taken_up:
            return
        pose, pp = self._base_pose(odom, self.clock.now()), self.plant_p
        r_g = base_to_world(wrist_centre(js.q), pose, pp.mount_xy, pp.mount_yaw)
        r_dg = self.path.p(self.s)
        self.pub_ref.put(GripperRef(r_dg=r_dg, s=self.s, C=0.0, r_g=r_g, r_b=base_position(pose, pp.mount_xy),
                                    done=self.s >= 1.0 and not self.wrap, t_plant=js.stamp))

    def _brake(self) -> None:
        self.pub_tau.put(JointTorque(tau=np.zeros(6), js_seq=self._last_js_seq, brake=True))

    # ---------------------------------------------------------------- life cycle
    def stop(self) -> None:
        """The final safe command: zero torque, brakes on."""
        with self.lock:
            self._brake()

    def health(self) -> Health:
        h = super().health()
        h.counters["pid_saturated"] = self.pid.saturated
        return h
