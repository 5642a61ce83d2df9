"""The Nomadic XR4000 base: holonomic (x, y, theta) following world-frame velocity commands.

The velocity follows the command through a first-order lag with acceleration limits; the
pose integrates the velocity. The base steps at its own fixed rate (``PlantParams.base_sim_hz``,
100 Hz by default: a tenth of the arm's 1 kHz, as nothing in the base is faster than its
0.1 s lag) and is advanced *on demand* to the plant time whenever something needs it (a
command, a sensor, ground truth), so its state never depends on when it is sampled.
Between two base steps the velocity is constant, so :meth:`Base.pose_at` is exact.

When no command arrives for ``cmd_timeout_s`` [s] (Safety.base_cmd_timeout_periods base
periods) the target becomes zero and the base decelerates to rest through the same lag and
limits (docs/design.md, "Safety behaviour"). :meth:`Base.hold` does the same at once, until the next command: the
plant's drive interlock while the arm's brakes are latched by its torque watchdog (``sim_plant.world``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from common.errors import ParamError
from common.frames import wrap_angle

__all__ = ["Base", "BaseDynamics", "wrap_angle"]  # wrap_angle lives in common.frames; sim_plant.sensors takes it here


@dataclass(frozen=True, slots=True)
class BaseDynamics:
    """First-order lag with acceleration limits, one base step of ``dt`` [s].

    .. math:: \\Delta v = (v_c - v)(1 - e^{-dt/T}),\\quad \\|\\Delta v_{xy}\\| \\le a_{max}\\,dt,
              \\quad |\\Delta\\omega| \\le \\alpha_{max}\\,dt

    T = ``lag_s`` [s], a_max = ``accel_max`` [m/s^2], alpha_max = ``alpha_max`` [rad/s^2]. The lag is
    discretised exactly, so the step response reaches 1 - 1/e of a small command after T
    whatever ``dt``.
    """

    lag_s: float
    accel_max: float
    alpha_max: float
    dt: float

    def __post_init__(self) -> None:
        for n in ("lag_s", "accel_max", "alpha_max", "dt"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ParamError(f"BaseDynamics.{n} must be a finite number > 0, got {v!r}")

    @property
    def blend(self) -> float:
        """[-] 1 - exp(-dt / T): the share of the velocity error removed per step (without limits)."""
        return 1.0 - math.exp(-self.dt / self.lag_s)

    def velocity_step(self, vx: float, vy: float, omega: float,
                      cx: float, cy: float, comega: float) -> tuple[float, float, float]:
        """Next velocity (vx, vy [m/s], omega [rad/s]) towards the command (cx, cy, comega)."""
        k = self.blend
        dvx, dvy, dw = (cx - vx) * k, (cy - vy) * k, (comega - omega) * k
        dv_max = self.accel_max * self.dt
        n = math.hypot(dvx, dvy)
        if n > dv_max:
            dvx, dvy = dvx * (dv_max / n), dvy * (dv_max / n)
        dw_max = self.alpha_max * self.dt
        dw = min(max(dw, -dw_max), dw_max)
        return vx + dvx, vy + dvy, omega + dw


class Base:
    """State of the base: pose (x, y [m], theta [rad]) of the base centre, world-frame velocity.

    Time ``t`` [s] is the start of the current base step; the velocity ``(vx, vy, omega)`` holds over
    ``[t, t + dt]``. ``on_step(vx, vy, omega, theta, dt)`` is called after every step with the
    velocity just applied and the heading at the step's start (the odometry integrates it).
    """

    def __init__(self, pose0: tuple[float, float, float], dyn: BaseDynamics, cmd_timeout_s: float,
                 on_step: Callable[[float, float, float, float, float], None] | None = None) -> None:
        if len(pose0) != 3 or not all(math.isfinite(v) for v in pose0):
            raise ParamError(f"Base: the start pose must be 3 finite numbers (x, y, theta), got {pose0!r}")
        if not cmd_timeout_s > 0:
            raise ParamError(f"Base: cmd_timeout_s must be > 0 s, got {cmd_timeout_s!r}")
        self.dyn = dyn
        self.cmd_timeout_s = cmd_timeout_s
        self.on_step = on_step
        self.x, self.y, self.theta = (float(v) for v in pose0)
        self.vx = self.vy = self.omega = 0.0
        self.cmd = (0.0, 0.0, 0.0)  #: latest command (vx, vy [m/s], omega [rad/s]), world frame
        self.t_cmd = -math.inf  #: [s] plant time of the latest command
        self.j = 0  #: base steps done; t = j * dt
        self.timed_out = True  #: no fresh command: the target is zero
        self.timeouts = 0  #: times the command went stale (fresh -> stale transitions)
        self.held = False  #: brought to rest by :meth:`hold`: the target is zero until the next command

    @property
    def t(self) -> float:
        return self.j * self.dyn.dt

    def command(self, t: float, vx: float, vy: float, omega: float) -> None:
        """Take a new world-frame command at plant time ``t`` [s] (advances the base to ``t`` first)."""
        self.advance_to(t)
        self.cmd = (vx, vy, omega)
        self.t_cmd = t
        self.held = False

    def hold(self, t: float) -> None:
        """From plant time ``t`` [s] on, the target is zero until the next :meth:`command`: the base decelerates to
        rest through its lag and limits, as on a command timeout (the command timeout itself runs on unchanged)."""
        self.advance_to(t)
        self.held = True

    def advance_to(self, t: float) -> None:
        """Run every base step that ends at or before ``t`` [s]."""
        dt = self.dyn.dt
        while (self.j + 1) * dt <= t + 1e-9:
            self._step(dt)

    def _step(self, dt: float) -> None:
        stale = self.t - self.t_cmd > self.cmd_timeout_s
        if stale and not self.timed_out:
            self.timeouts += 1
        self.timed_out = stale
        cx, cy, cw = (0.0, 0.0, 0.0) if stale or self.held else self.cmd
        self.vx, self.vy, self.omega = self.dyn.velocity_step(self.vx, self.vy, self.omega, cx, cy, cw)
        theta0 = self.theta
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.theta += self.omega * dt
        self.j += 1
        if self.on_step is not None:
            self.on_step(self.vx, self.vy, self.omega, theta0, dt)

    def pose_at(self, t: float) -> tuple[float, float, float]:
        """Pose (x, y [m], theta [rad], theta wrapped to [-pi, pi)) at plant time ``t`` >= the base's time."""
        self.advance_to(t)
        h = max(t - self.t, 0.0)
        return self.x + self.vx * h, self.y + self.vy * h, wrap_angle(self.theta + self.omega * h)

    @property
    def speed(self) -> float:
        """||v_b|| [m/s]."""
        return math.hypot(self.vx, self.vy)
