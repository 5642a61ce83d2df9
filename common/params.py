"""Parameters: the paper's values as defaults, one frozen object per concern.

Every physical quantity carries its unit in its docstring line. Each dataclass
validates itself in ``__post_init__`` and raises :class:`~common.errors.ParamError`
naming the field and the rule. ``Params`` aggregates the sections; the scenario
loader (``common.scenario``) builds it from TOML tables of the same names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from common.errors import ParamError


def _positive(obj: object, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        vals = v if isinstance(v, tuple) else (v,)
        for x in vals:
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
                raise ParamError(f"{type(obj).__name__}.{n} must be a finite number > 0, got {v!r}")


def _non_negative(obj: object, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        vals = v if isinstance(v, tuple) else (v,)
        for x in vals:
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
                raise ParamError(f"{type(obj).__name__}.{n} must be a finite number >= 0, got {v!r}")


def _length(obj: object, n: int, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if len(v) != n:
            raise ParamError(f"{type(obj).__name__}.{name} must have {n} values, got {len(v)}")


@dataclass(frozen=True, slots=True)
class PaperParams:
    """The method's parameters (docs/method.md, "Parameters"); defaults are the experiment's values."""

    R_min: float = 0.40  #: [m] cylindrical; below it the reference point stops and waits
    R_LA: float = 0.48  #: [m] cylindrical; below it the base backs off at full speed
    R_LG: float = 0.56  #: [m] cylindrical; lower edge of the dead zone
    R_UG: float = 0.64  #: [m] spherical; upper edge of the dead zone
    R_UA: float = 0.72  #: [m] spherical; above it the base approaches at full speed
    R_max: float = 0.80  #: [m] spherical; above it the reference point stops and waits
    V_max: float = 0.2  #: [m/s] speed bound of both base behaviours
    gamma: float = 0.05  #: [-] discrete gripper gain per Cartesian step, in (0, 1)
    R_L: float = 0.3  #: [m] obstacle field is V_max inside R_L
    R_U: float = 0.6  #: [m] obstacle field is zero outside R_U
    v_ref: float = 0.05  #: [m/s] virtual-vehicle speed bound along the path (< V_max)
    alpha: float = 10.0  #: [1/m] virtual-vehicle slow-down with tracking error: exp(-alpha ||r_g,err||)
    C_ramp: float = 0.0  #: [m] width of an optional smooth ramp of C at R_min / R_max (0: the paper's step)

    def __post_init__(self) -> None:
        _positive(self, "R_min", "R_LA", "R_LG", "R_UG", "R_UA", "R_max", "V_max", "gamma", "R_L", "R_U", "v_ref")
        _non_negative(self, "alpha", "C_ramp")
        if not self.R_min < self.R_LA < self.R_LG:
            raise ParamError(f"PaperParams: need R_min < R_LA < R_LG, got {self.R_min}, {self.R_LA}, {self.R_LG}")
        if not self.R_UG < self.R_UA < self.R_max:
            raise ParamError(f"PaperParams: need R_UG < R_UA < R_max, got {self.R_UG}, {self.R_UA}, {self.R_max}")
        if not self.R_LG < self.R_UG:
            raise ParamError(f"PaperParams: need R_LG < R_UG (a dead zone), got {self.R_LG}, {self.R_UG}")
        if not self.R_L < self.R_U:
            raise ParamError(f"PaperParams: need R_L < R_U, got {self.R_L}, {self.R_U}")
        if not self.gamma < 1.0:
            raise ParamError(f"PaperParams.gamma must be in (0, 1), got {self.gamma}")
        if not self.v_ref < self.V_max:
            raise ParamError(f"PaperParams: need v_ref < V_max so the base can keep up, got {self.v_ref}, {self.V_max}")

    @property
    def z_max(self) -> float:
        """[m] height restriction |z_dg| <= sqrt(R_UG^2 - R_LG^2) (docs/method.md, "Parameters")."""
        return math.sqrt(self.R_UG**2 - self.R_LG**2)


@dataclass(frozen=True, slots=True)
class Rates:
    """Loop rates [Hz] (docs/design.md, "Rates and loops")."""

    plant_hz: float = 1000.0  #: [Hz] arm dynamics integration and joint encoders
    plant_substeps: int = 1  #: [-] integration sub-steps per plant tick
    pid_hz: float = 1000.0  #: [Hz] joint PID
    cart_hz: float = 65.0  #: [Hz] virtual vehicle, gripper update, IK
    odom_hz: float = 5.0  #: [Hz] odometry
    scan_hz: float = 10.0  #: [Hz] laser scan
    base_hz: float = 2.0  #: [Hz] base behaviours and arbitration
    truth_hz: float = 65.0  #: [Hz] ground truth for telemetry
    health_hz: float = 1.0  #: [Hz] health / loop statistics

    def __post_init__(self) -> None:
        _positive(self, *(f.name for f in fields(self)))
        if int(self.plant_substeps) != self.plant_substeps:
            raise ParamError(f"Rates.plant_substeps must be an integer, got {self.plant_substeps}")


#: [s] the largest loop delay the PID's tuning is specified for (ArmParams): torque_age_max_s may not exceed it
TORQUE_AGE_LIMIT_S = 0.005


@dataclass(frozen=True, slots=True)
class Safety:
    """Fault thresholds (docs/design.md, "Safety behaviour")."""

    torque_timeout_s: float = 0.05  #: [s] plant: no accepted torque for this long (plant time, every tick) -> brakes
    #: [s] plant: a torque answering a joint state older than this (plant time, whole ticks: K) is refused; the arm
    #: does not answer a state arriving this late. At most half the PID's delay margin (8 to 9 ms: stable with 8
    #: ticks of delay, a limit cycle with 9; docs/safety.md, tests/rt_arm/test_pid.py), and at most 5 ms
    torque_age_max_s: float = 0.004
    base_cmd_timeout_periods: float = 3.0  #: [-] plant: base periods without cmd_vel -> decelerate to rest
    odom_stale_s: float = 0.5  #: [s] arm: odometry older -> C = 0 and hold
    odom_frozen_s: float = 1.0  #: [s] arm, base: pose unchanged this long while the base moves -> frozen odometry
    odom_frozen_retry_s: float = 3.0  #: [s] frozen odometry is judged again after this long (common.plausibility)
    joint_state_stale_s: float = 0.01  #: [s] arm: joint state older -> hold policy
    ref_stale_s: float = 0.5  #: [s] base: gripper reference older -> zero velocity
    scan_stale_s: float = 0.5  #: [s] base: scan older -> zero velocity
    ontime_tolerance_s: float = 0.005  #: [s] arm: a tick later than this is its own stall, not its inputs' silence
    #: (the plant counts its late ticks apart, for the statistics only: its watchdog counts every tick)

    def __post_init__(self) -> None:
        _positive(self, *(f.name for f in fields(self)))
        if self.torque_age_max_s > TORQUE_AGE_LIMIT_S:
            raise ParamError(f"Safety.torque_age_max_s must be at most {TORQUE_AGE_LIMIT_S} s (the PID's gains hold "
                             f"their margin up to that loop delay), got {self.torque_age_max_s}")

    def torque_age_ticks(self, plant_hz: float) -> int:
        """K: the oldest joint state [plant ticks] a torque may answer and still be applied."""
        return int(self.torque_age_max_s * plant_hz + 1e-9)



@dataclass(frozen=True, slots=True)
class PlantParams:
    """The simulated robot (docs/robot.md; the XR4000 values are plausible choices, all parameters)."""

    base_radius: float = 0.3  #: [m] base footprint radius (contact check)
    base_lag_s: float = 0.1  #: [s] first-order velocity lag of the base
    base_accel_max: float = 0.5  #: [m/s^2] translational acceleration limit
    base_alpha_max: float = 1.0  #: [rad/s^2] rotational acceleration limit
    mount_xy: tuple[float, float] = (0.0, 0.0)  #: [m] joint-1 axis in the base frame
    mount_yaw: float = 0.0  #: [rad] arm base frame yaw relative to the base frame
    odom_noise_pos: float = 0.0005  #: [m] white noise std on odometry position (wheel odometry errs mostly by drift)
    odom_noise_theta: float = 0.0005  #: [rad] white noise std on odometry heading
    odom_drift_scale: float = 0.01  #: [-] wheel scale error: odometry distance / true distance - 1
    odom_drift_theta_rate: float = 0.002  #: [rad/s] heading drift while moving, per m/s
    laser_rays: int = 720  #: [-] rays over 360 degrees (0.5 degree steps)
    laser_range_max: float = 8.0  #: [m] maximum range; no return -> range_max
    laser_noise: float = 0.005  #: [m] range noise std
    # sensor realism (sim_plant.sensors, docs/sensors.md: the model, typical values and their sources); all off
    # here and in paper.toml, on in tracking-realistic
    laser_dropout: float = 0.0  #: [-] share of rays with no return (they read laser_range_max)
    laser_spurious: float = 0.0  #: [-] share of rays with a spurious short return, uniform in [0, true range)
    laser_mixed: float = 0.0  #: [-] chance that a ray at a range edge reads between the near and the far range
    odom_noise_v: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: [m/s, m/s, rad/s] white noise std on the
    #: odometry's body-frame velocity (x, y, omega), drawn per base step (PlantParams.base_sim_hz)
    odom_slip_rate: float = 0.0  #: [1/s] wheel-slip bursts per second of motion (Poisson)
    odom_slip_size: float = 0.0  #: [-] std of a burst's over-read: odometry motion / true motion - 1 during it
    odom_slip_s: float = 0.3  #: [s] duration of a wheel-slip burst
    odom_scale_xy: tuple[float, float] = (0.0, 0.0)  #: [-] scale errors of the body x and y axes on top of
    #: odom_drift_scale (separate x and y wheel scale errors)
    friction: bool = True  #: viscous and Coulomb joint friction on/off
    coulomb_smoothing: float = 0.01  #: [rad/s] tanh smoothing width of Coulomb friction near zero velocity
    tau_max: tuple[float, ...] = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)  #: [N m] joint torque limits
    base_sim_hz: float = 100.0  #: [Hz] base kinematics and odometry integration rate (a divisor of plant_hz)
    base_speed_max: float = 1.0  #: [m/s] commands above this translational speed are scaled down (counted)
    base_omega_max: float = 1.0  #: [rad/s] commands above this turn rate are clipped (counted)

    def __post_init__(self) -> None:
        _positive(self, "base_radius", "base_lag_s", "base_accel_max", "base_alpha_max", "laser_rays",
                  "laser_range_max", "tau_max", "coulomb_smoothing", "base_sim_hz",
                  "base_speed_max", "base_omega_max")
        _non_negative(self, "odom_noise_pos", "odom_noise_theta", "odom_drift_scale", "laser_noise",
                      "laser_dropout", "laser_spurious", "laser_mixed", "odom_noise_v", "odom_slip_rate",
                      "odom_slip_size")
        _positive(self, "odom_slip_s")
        for n in ("laser_dropout", "laser_spurious", "laser_mixed"):
            if getattr(self, n) > 1.0:
                raise ParamError(f"PlantParams.{n} is a share and must be in [0, 1], got {getattr(self, n)}")
        if self.laser_dropout + self.laser_spurious > 1.0:
            raise ParamError("PlantParams: laser_dropout + laser_spurious must be at most 1, got "
                             f"{self.laser_dropout + self.laser_spurious}")
        for v in self.odom_scale_xy:
            if not (math.isfinite(v) and abs(v) < 0.5):
                raise ParamError(f"PlantParams.odom_scale_xy must be finite and within (-0.5, 0.5), got "
                                 f"{self.odom_scale_xy}")
        _length(self, 6, "tau_max")
        _length(self, 3, "odom_noise_v")
        _length(self, 2, "odom_scale_xy")
        _length(self, 2, "mount_xy")


@dataclass(frozen=True, slots=True)
class ArmParams:
    """The arm controller (rt_arm): PID gains per joint and IK options.

    Gains (tuned on sim_plant, tests/rt_arm/test_pid.py): with J the joint inertia including the armature
    (about 3.8, 4.4, 0.94, 0.19, 0.17, 0.19 kg m^2), kp = J wn^2, kd = 2 zeta J wn, ki = 0.3 wn kp, with
    wn = 60, 60, 75, 75, 75, 75 rad/s and zeta = 1.1, 1.15, 1, 1, 1, 1. i_max covers gravity (joint 2 up to
    46 N m, joint 3 up to 9 N m) plus Coulomb friction (27, 14, 7, 1.3, 1.0, 0.8 N m), no more: a larger
    clamp only adds overshoot. A 0.1 rad step settles within 2 % in under 0.25 s with under 5 % overshoot,
    also with up to 5 ms of loop delay.
    """

    kp: tuple[float, ...] = (14000.0, 16000.0, 5300.0, 1100.0, 960.0, 1100.0)  #: [N m/rad]
    ki: tuple[float, ...] = (250000.0, 290000.0, 120000.0, 24000.0, 22000.0, 24000.0)  #: [N m/(rad s)]
    kd: tuple[float, ...] = (500.0, 610.0, 140.0, 28.0, 26.0, 28.0)  #: [N m s/rad]
    i_max: tuple[float, ...] = (40.0, 75.0, 25.0, 3.0, 3.0, 2.0)  #: [N m] integral term clamp (anti-windup)
    gravity_ff: bool = False  #: add Pinocchio gravity torque as feed-forward (the paper used plain PID)
    odometry_compensation: bool = True  #: predict the base pose between odometry samples, in the arm and the base
    #: (common.estimator; paper.toml: off)
    odom_blend_s: float = 0.2  #: [s] with odometry_compensation, each new sample's innovation is blended into the
    #: arm's base estimate over this long (0: at once; common.estimator.PosePredictor)
    feedforward: bool = True  #: reference feed-forward in the gripper law, the command placed where the base will be
    #: one Cartesian period on (rt_arm.gripper.gripper_update; paper.toml: off)
    joint_ff: bool = True  #: PID set-points ramped at the PID rate between Cartesian steps, their velocity fed
    #: forward through kd (rt_arm.pid.SetPointRamp; paper.toml: off)
    pid_trigger: str = "joint_state"  #: "joint_state": PID on each joint_state (lowest latency); "clock": 1 kHz task
    js_brake_s: float = 0.1  #: [s] joint state silent this long (own on-time ticks) -> request brakes
    max_joint_step: float = 0.3  #: [rad] a set-point moving more than this in one Cartesian step is refused (held)
    ws_margin: float = 0.005  #: [m] unreachable commands are clamped to the workspace shrunk by this margin

    def __post_init__(self) -> None:
        _non_negative(self, "kp", "ki", "kd", "i_max")
        _length(self, 6, "kp", "ki", "kd", "i_max")
        _positive(self, "js_brake_s", "max_joint_step", "ws_margin")
        _non_negative(self, "odom_blend_s")
        if self.pid_trigger not in ("joint_state", "clock"):
            raise ParamError(f"ArmParams.pid_trigger must be 'joint_state' or 'clock', got {self.pid_trigger!r}")
        if not self.ws_margin < 0.1:
            raise ParamError(f"ArmParams.ws_margin must be < 0.1 m, got {self.ws_margin}")


@dataclass(frozen=True, slots=True)
class BaseParams:
    """The base controller (base_host): perception and arbitration tuning."""

    cluster_gap: float = 0.15  #: [m] consecutive returns farther apart start a new obstacle
    min_cluster_points: int = 2  #: [-] smaller clusters are noise
    range_min: float = 0.05  #: [m] returns closer than this are ignored (self-hits)
    #: drop a return no neighbouring ray confirms (a spurious short return: base_host.perception; paper.toml: off)
    isolated_filter: bool = True
    closest_band: float = 0.02  #: [m] ~4x range noise: returns this near a cluster's shortest set its bearing
    deadlock_tol: float = 0.05  #: [m/s] anti-deadlock tolerance band on ||v_ba + v_bo|| and V_max - ||v_ba||
    boundary_side: int = 1  #: +1: follow the obstacle boundary counter-clockwise; -1: clockwise (when geometry ties)
    side_lean_tol: float = 0.005  #: [m/s] tangential lean of v_ba below which the side is boundary_side
    boundary_hold: bool = True  #: keep following the boundary while the obstacle blocks v_ba (False: paper's band only)
    #: turn the base to keep the reference inside joint 1's sector (base_host.heading; paper.toml: off)
    heading_control: bool = True
    omega_max: float = 0.3  #: [rad/s] bound of the heading behaviour's turn rate
    heading_margin: float = 0.5  #: [rad] (~29 deg) from joint 1's limit to the full turn rate
    heading_band: float = 0.7  #: [rad] (~40 deg) ramp from the dead band's edge to the full turn rate

    def __post_init__(self) -> None:
        _positive(self, "cluster_gap", "min_cluster_points", "deadlock_tol", "omega_max", "heading_band")
        _non_negative(self, "heading_margin")
        _non_negative(self, "range_min", "side_lean_tol", "closest_band")
        if self.boundary_side not in (1, -1):
            raise ParamError(f"BaseParams.boundary_side must be +1 or -1, got {self.boundary_side}")


@dataclass(frozen=True, slots=True)
class LocalisationParams:
    """Laser landmark localisation on the base (base_host.localisation; paper.toml: off)."""

    landmarks: bool = False  #: correct the odometry from the laser against the scenario's known obstacles
    range_noise: float = 0.005  #: [m] laser range noise std the fits assume (their residual std is floored at it)
    segment_gap: float = 0.05  #: [m] consecutive returns farther apart start a new segment
    min_points: int = 5  #: [-] fewer returns in a segment: not fitted
    rms_max: float = 0.015  #: [m] a fit with a larger residual RMS is not a landmark (an outlier, two run together)
    gate: float = 13.8  #: [-] chi-square gate on an innovation's Mahalanobis distance d^2 (2 dof, 99.9 %)
    r_inflate: float = 2.0  #: [-] factor on a fit's covariance (model error: caps, the scan's own noise)
    r_floor_m: float = 0.002  #: [m] std added to a wall's rho: a line fit of hundreds of points is not better than
    #: the scan's timing and the motion during it (a circle's few points are not that precise: no floor)
    r_floor_rad: float = 0.002  #: [rad] the same for a wall's direction alpha
    stale_s: float = 1.0  #: [s] arm, base: a correction older than this -> raw odometry (counted)
    jump_m: float = 0.05  #: [m] arm, base: a correction moving the pose more than this at once is refused
    jump_rad: float = 0.05  #: [rad] the same for the heading
    # knowing when not to trust the map (base_host.localisation, "Consistency")
    assoc_m: float = 0.15  #: [m] a fit this near its landmark's prediction is that landmark's measurement (tested)
    assoc_rad: float = 0.15  #: [rad] the same for a wall's direction
    nis_window: int = 10  #: [-] a landmark's consistency is judged over its last this many measurements (1 s)
    nis_max: float = 6.0  #: [-] map_mismatch when the full window's mean d^2 (each clipped at the gate) exceeds this
    #: (consistent: about 2; chi-square of 2 x 10 dof beyond 99.999 %, as consecutive d^2 are correlated)
    # the filter's odometry noise model (base_host.ekf, "Motion"; docs/sensors.md, "Localisation under realistic
    # odometry"): the defaults are the ideal odometry's (white read noise modelled as a random walk per increment)
    odom_walk: tuple[float, float] = (0.0002, 0.0002)  #: [m, rad] the odometry's random walk per increment
    #: (position, heading: s_0, s_th)
    odom_slip: float = 0.0  #: [m/sqrt(m)] random walk of the position per metre travelled (wheel slip: r_s)
    odom_read: tuple[float, float] = (0.0, 0.0)  #: [m, rad] the odometry's read noise (position, heading), not
    #: integrated: added to each landmark measurement's noise (o_pos, o_th)
    start_search: tuple[float, float] = (0.0, 0.0)  #: [m, rad] global localisation: the start is known only within
    #: this distance and heading of the odometry's; the scans are matched to the map over that region before any
    #: estimate goes out (base_host.landmarks.global_match); (0, 0): the odometry's start is the truth's

    def __post_init__(self) -> None:
        _positive(self, "range_noise", "segment_gap", "min_points", "rms_max", "gate", "r_inflate", "stale_s",
                  "jump_m", "jump_rad", "assoc_m", "assoc_rad", "nis_window", "nis_max")
        _non_negative(self, "start_search", "r_floor_m", "r_floor_rad", "odom_walk", "odom_slip", "odom_read")
        _length(self, 2, "start_search")
        _length(self, 2, "odom_walk")
        _length(self, 2, "odom_read")
        if self.start_search[0] > 1.0 or self.start_search[1] > 0.5:
            raise ParamError(f"LocalisationParams.start_search must be at most (1 m, 0.5 rad), got {self.start_search}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ParamError(f"LocalisationParams.min_points must be an integer >= 3, got {self.min_points}")
        if int(self.nis_window) != self.nis_window or self.nis_window < 2:
            raise ParamError(f"LocalisationParams.nis_window must be an integer >= 2, got {self.nis_window}")


@dataclass(frozen=True, slots=True)
class Params:
    """Everything configurable, one section per concern; TOML tables have the same names."""

    paper: PaperParams = field(default_factory=PaperParams)
    rates: Rates = field(default_factory=Rates)
    safety: Safety = field(default_factory=Safety)
    plant: PlantParams = field(default_factory=PlantParams)
    arm: ArmParams = field(default_factory=ArmParams)
    base: BaseParams = field(default_factory=BaseParams)
    localisation: LocalisationParams = field(default_factory=LocalisationParams)
