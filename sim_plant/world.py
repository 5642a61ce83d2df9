"""The simulated world: arm, base, sensors, watchdog and ground truth on one plant time line.

:class:`PlantWorld` is the simulation object the plant node wraps (and tests drive directly).
Plant time is ``t = k dt`` after ``k`` ticks of ``dt = 1 / Rates.plant_hz`` [s]: fixed steps, never
stretched. The arm steps every tick; the base (and the odometry it feeds) steps at
``PlantParams.base_sim_hz`` and is advanced on demand (see ``sim_plant.base``).

Ground truth (docs/method.md, "Frames and notation"; world z = 0 at shoulder height):

.. math:: r_b = (x, y, 0) + R_z(\\theta)\\,(m_x, m_y, 0),\\qquad
          r_g = r_b + R_z(\\theta + \\psi_m)\\,p_{wc}(q)

with (m_x, m_y) = ``mount_xy`` [m], psi_m = ``mount_yaw`` [rad], p_wc the wrist centre in the
shoulder frame; clearance [m] is the distance from the base centre to the nearest obstacle surface,
and contact means clearance < ``base_radius``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common import puma560
from common.frames import base_position, base_to_world
from common.scenario import Scenario
from sim_plant.arm import Arm
from sim_plant.base import Base, BaseDynamics
from sim_plant.sensors import (
    LASER,
    LASER_REAL,
    ODOM,
    ODOM_REAL,
    Laser,
    LaserRealism,
    Odometry,
    OdomRealism,
    noise_streams,
)
from sim_plant.watchdog import TorqueWatchdog

#: [m] clearance reported when the world has no obstacle (messages carry finite numbers only)
NO_OBSTACLE_CLEARANCE = 1000.0


@dataclass(frozen=True, slots=True)
class TruthSample:
    """Ground truth at plant time ``t`` [s]."""

    t: float
    base: tuple[float, float, float]  #: [m, m, rad] base-centre pose
    v_b: tuple[float, float]  #: [m/s] base velocity, world frame
    r_b: np.ndarray  #: [m] base position on the joint-1 axis at shoulder height, world
    r_g: np.ndarray  #: [m] gripper (wrist-centre) position, world
    clearance: float  #: [m] base centre to the nearest obstacle surface
    contact: bool  #: clearance < base_radius


class PlantWorld:
    """Arm + base + sensors of one scenario, stepped by :meth:`step` at ``Rates.plant_hz``."""

    def __init__(self, scenario: Scenario, q0: np.ndarray) -> None:
        P = scenario.params
        pp, rates, safety = P.plant, P.rates, P.safety
        self.scenario = scenario
        self.params = pp
        self.dt = 1.0 / rates.plant_hz
        self.k = 0  #: plant ticks done; plant time t = k dt
        self.arm = Arm(q0, pp, self.dt, int(rates.plant_substeps))
        self.watchdog = TorqueWatchdog(safety.torque_timeout_s, safety.ontime_tolerance_s, self.dt)
        self.torque_age_max = safety.torque_age_ticks(rates.plant_hz)  #: K [ticks]: older answers are refused
        #: [s] plant time: a command to move on older odometry is refused: the odometry the base may act on
        #: (Safety.odom_stale_s), plus one base period for the command to reach the plant
        self.cmd_age_max = safety.odom_stale_s + 1.0 / rates.base_hz
        rngs = noise_streams(scenario.seed)
        # the odometry starts where the robot believes it is ([world] start_error off the truth)
        self.odometry = Odometry(scenario.odom_start, pp.odom_drift_scale, pp.odom_drift_theta_rate,
                                 pp.odom_noise_pos, pp.odom_noise_theta, rngs[ODOM],
                                 OdomRealism(np.asarray(pp.odom_noise_v, dtype=float), pp.odom_slip_rate,
                                             pp.odom_slip_size, pp.odom_slip_s,
                                             (float(pp.odom_scale_xy[0]), float(pp.odom_scale_xy[1])),
                                             rngs[ODOM_REAL]))
        base_every = max(1, round(rates.plant_hz / pp.base_sim_hz))
        self.base = Base(scenario.base_start,
                         BaseDynamics(pp.base_lag_s, pp.base_accel_max, pp.base_alpha_max, base_every * self.dt),
                         safety.base_cmd_timeout_periods / rates.base_hz, on_step=self.odometry.integrate)
        # the plant's laser and contact check see the world ([world] obstacles), which need not be the map
        self.laser = Laser(scenario.world, pp.laser_rays, pp.laser_range_max, pp.laser_noise, rngs[LASER],
                           LaserRealism(pp.laser_dropout, pp.laser_spurious, pp.laser_mixed, rngs[LASER_REAL]))
        self.obstacles = scenario.world
        self.mount_xy = (float(pp.mount_xy[0]), float(pp.mount_xy[1]))
        self.mount_yaw = float(pp.mount_yaw)
        self.watchdog_trips = 0  #: times the watchdog engaged the brakes
        #: the watchdog's silence reached its timeout since the last accepted torque: the brakes are on (engaged by it
        #: or by an earlier brake request) and latched, and the base is held at rest (drive interlock, docs/safety.md)
        self.watchdog_latched = False
        self.base_held_for_arm = 0  #: times the interlock brought the base to rest (latch transitions)
        self.brake_requests = 0  #: torque commands asking for brakes
        self.torque_rejected = 0  #: torque commands refused (not 6 finite numbers)
        self.torque_stale = 0  #: torque commands refused: answering a joint state more than K ticks old
        self.cmd_rejected = 0  #: base commands refused (not finite)
        self.cmd_stale = 0  #: base commands to move refused: computed from odometry older than cmd_age_max
        self.cmd_limited = 0  #: base commands scaled down to base_speed_max / base_omega_max
        self.cmd_held = 0  #: base commands to move refused: the arm's brakes latched by the watchdog

    @property
    def t(self) -> float:
        """Plant time [s]."""
        return self.k * self.dt

    # ---- inputs
    def command_torque(self, tau: np.ndarray, brake: bool = False, age: int = 0) -> bool:
        """A torque command [N m] arrives, answering the joint state of ``age`` plant ticks ago: feed the watchdog;
        brake or (re)lease the brakes (an accepted torque ends the watchdog's latch). A brake request is always obeyed
        (it feeds the watchdog but ends no latch).

        Returns False (and changes nothing: no watchdog feed, the brakes stay as they are) when ``tau`` is not 6
        finite numbers (``torque_rejected``) or ``age`` exceeds K = ``torque_age_max`` ticks (``torque_stale``: a
        loop closed with more delay than that is outside the PID's margin, docs/safety.md).
        """
        if brake:
            self.watchdog.feed()
            self.brake_requests += 1
            self.arm.engage_brakes()
            return True
        if age > self.torque_age_max:
            self.torque_stale += 1
            return False
        if not self.arm.set_torque(tau):
            self.torque_rejected += 1
            return False
        self.watchdog.feed()
        self.watchdog_latched = False
        if self.arm.braked:
            self.arm.release_brakes()
        return True

    def command_base(self, vx: float, vy: float, omega: float, t_odom: float | None = None) -> bool:
        """A world-frame base command (vx, vy [m/s], omega [rad/s]) arrives at the current plant time, computed from
        the odometry of plant time ``t_odom`` [s] (None: not judged). A command to move on odometry older than
        ``cmd_age_max`` [s] of plant time (or on odometry from after now: another plant's) is refused (``cmd_stale``:
        it does not reset the base's command timeout), and so is one to move while the arm's brakes are latched by
        the watchdog (``cmd_held``: the base is held at rest, :meth:`step`); a command to rest is always obeyed."""
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
            self.cmd_rejected += 1
            return False
        moving = vx != 0.0 or vy != 0.0 or omega != 0.0
        if moving and self.watchdog_latched:
            self.cmd_held += 1
            return False
        if moving and t_odom is not None and not -self.dt <= self.t - t_odom <= self.cmd_age_max:
            self.cmd_stale += 1
            return False
        v, v_max, w_max = math.hypot(vx, vy), self.params.base_speed_max, self.params.base_omega_max
        if v > v_max or abs(omega) > w_max:
            self.cmd_limited += 1
            if v > v_max:
                vx, vy = vx * v_max / v, vy * v_max / v
            omega = min(max(omega, -w_max), w_max)
        self.base.command(self.t, vx, vy, omega)
        return True

    def hold(self) -> None:
        """Safe state: brakes on, base commanded to rest."""
        self.arm.engage_brakes()
        self.base.command(self.t, 0.0, 0.0, 0.0)

    # ---- time
    def step(self, lateness: float = 0.0) -> None:
        """One plant tick of dt [s]; ``lateness`` [s]: how late the tick started (watchdog on-time counting).

        Torque silence of the watchdog's timeout brakes the arm (unless a brake request already has) and, once the
        arm has been heard at all, latches: the base is brought to rest from this tick (:meth:`Base.hold`: its lag
        and acceleration limits, as on a command timeout) and refuses commands to move until an accepted torque has
        released the brakes; then the next accepted command drives it again. A platform does not carry an arm whose
        controller went silent."""
        arm, wd = self.arm, self.watchdog
        if wd.tick(lateness):
            if not arm.braked:
                arm.engage_brakes()
                self.watchdog_trips += 1
            if wd.fed and not self.watchdog_latched:
                self.watchdog_latched = True
                self.base.hold(self.t)
                self.base_held_for_arm += 1
        arm.step()
        self.k += 1

    def run(self, duration: float, lateness: float = 0.0) -> None:
        """Step for ``duration`` [s] (rounded to whole ticks)."""
        for _ in range(round(duration / self.dt)):
            self.step(lateness)

    # ---- sensors and truth
    def odom(self) -> tuple[float, float, float, float, float, float]:
        """Odometry (x, y [m], theta [rad], vx, vy [m/s], omega [rad/s]) at the current plant time."""
        self.base.advance_to(self.t)
        return self.odometry.read()

    def scan(self) -> np.ndarray:
        """Laser ranges [m] (base frame, angle_min = -pi, angle_step = 2 pi / rays) at the current plant time."""
        x, y, th = self.base.pose_at(self.t)
        return self.laser.scan(x, y, th)

    def clearance(self, x: float, y: float) -> float:
        """[m] distance from (x, y) to the nearest obstacle surface (NO_OBSTACLE_CLEARANCE if none)."""
        p = (x, y)
        return min((o.distance(p) for o in self.obstacles), default=NO_OBSTACLE_CLEARANCE)

    def truth(self) -> TruthSample:
        """Ground truth at the current plant time."""
        t = self.t
        x, y, th = self.base.pose_at(t)
        pose = (x, y, th)
        rb = base_position(pose, self.mount_xy)
        rg = base_to_world(puma560.wrist_centre(self.arm.q), pose, self.mount_xy, self.mount_yaw)
        clr = self.clearance(x, y)
        return TruthSample(t, (x, y, th), (self.base.vx, self.base.vy), rb, rg, clr,
                           clr < self.params.base_radius)

    def counters(self) -> dict[str, int]:
        """Fault and event counters for health."""
        d = self.watchdog.counters()
        d.update(watchdog_trips=self.watchdog_trips, brake_requests=self.brake_requests,
                 torque_rejected=self.torque_rejected, torque_stale=self.torque_stale, tau_clipped=self.arm.tau_clipped,
                 limit_hits=self.arm.limit_hits, numeric_faults=self.arm.numeric_faults,
                 braked=int(self.arm.braked),
                 cmd_rejected=self.cmd_rejected, cmd_stale=self.cmd_stale, cmd_limited=self.cmd_limited,
                 cmd_held=self.cmd_held, base_held_for_arm=self.base_held_for_arm,
                 base_held=int(self.watchdog_latched), base_cmd_timeouts=self.base.timeouts)
        return d

