"""Base pose between odometry samples (``ArmParams.odometry_compensation``; docs/method.md, Theorem 4.5 remark).

One predictor for both processes, so that they act on the same estimate: the arm (``rt_arm.node``) for the
gripper law and its error estimate, the base (``base_host.node``) for the arm coordination r_dgb = r_dg - r_b.
It is pure (no clock, no I/O) and lives in common so that neither process package imports the other.

The paper's arm believes the base stands still between 5 Hz odometry samples, so the world-frame gripper
error grows by up to |v_b| * 0.2 s before each correction (the 5 Hz peak of Figure 7). With compensation
the arm extrapolates the last odometry sample with the velocity it carries:

.. math::  \\hat x(t) = x_k + v_{x,k} \\tau,\\quad \\hat y(t) = y_k + v_{y,k} \\tau,\\quad
           \\hat\\theta(t) = \\theta_k + \\omega_k \\tau,\\qquad \\tau = \\mathrm{clamp}(t - t_k, 0, \\tau_{max})

with t_k the sample's arrival time on the receiver's own clock [s] (no clock agreement between hosts needed) and
tau_max [s] a bound on the extrapolation (the nodes use ``Safety.odom_stale_s``: older odometry stops the
reference and the base anyway). The arm also asks for the pose one Cartesian period ahead, tau = age + T, where
the command it forms will be reached (``ArmParams.feedforward``).

The arm's :class:`PosePredictor` adds continuity across samples (docs/experiment.md, "Error budget"):
a new sample's innovation (the new prediction less the old one, at the moment the sample is taken) is not applied
at once but blended in linearly over blend_s = b [s]:

.. math::  \\hat p(t) = p_{new}(t) + (1 - \\min(1, (t - t_k) / b)) \\, (p_{old}(t_k) - p_{new}(t_k))

The estimate is continuous, so the arm, which holds its command in the world, follows a correction as a ramp
over b instead of a step within one 65 Hz period; it converges to the odometry-based prediction after b. The
innovation itself (noise, drift, an acceleration the constant-velocity guess missed: up to a tau^2 / 2 = 10 mm at
the base's 0.5 m/s^2 over one 0.2 s period) is the same; only its application is spread. (A second-order guess
from the last two samples' velocities was measured too, and not needed once the innovation is blended.)
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
#: [m] a larger innovation is applied at once: a pose jump (a restarted plant), not a missed prediction
BLEND_MAX = 0.05


def predict_pose(pose: Vec3, velocity: Vec3, tau: float, tau_max: float) -> Vec3:
    """(x, y [m], theta [rad]) extrapolated by ``tau`` [s] (clamped to [0, tau_max]) at the world-frame
    ``velocity`` (vx, vy [m/s], omega [rad/s])."""
    tau = min(max(tau, 0.0), tau_max)
    return (pose[0] + velocity[0] * tau, pose[1] + velocity[1] * tau, pose[2] + velocity[2] * tau)


def angle_diff(a: float, b: float) -> float:
    """a - b [rad] wrapped to (-pi, pi]."""
    d = math.fmod(a - b, 2.0 * math.pi)
    if d > math.pi:
        d -= 2.0 * math.pi
    elif d <= -math.pi:
        d += 2.0 * math.pi
    return d


class PosePredictor:
    """The base pose between odometry samples: :func:`predict_pose` on the last sample, the innovation of each new
    sample blended in over ``blend_s`` [s] (0: at once, the plain predictor); ``tau_max`` [s] as there.

    Feed every sample once with :meth:`add` (its pose, velocity and arrival time on the caller's clock); ask
    :meth:`at` for the pose at any time t [s] of that clock.
    """

    __slots__ = ("tau_max", "blend_s", "_sample", "_offset", "_t_offset")

    def __init__(self, tau_max: float, blend_s: float) -> None:
        self.tau_max, self.blend_s = tau_max, blend_s
        self._sample: tuple[Vec3, Vec3, float] | None = None  #: pose, velocity, t_rx
        self._offset: Vec3 = ZERO3
        self._t_offset = 0.0

    def _raw(self, t: float) -> Vec3:
        pose, v, t_rx = self._sample  # type: ignore[misc]
        return predict_pose(pose, v, t - t_rx, self.tau_max)

    def at(self, t: float) -> Vec3:
        """(x, y [m], theta [rad]) at ``t`` [s]; the last sample's pose before any prediction is possible."""
        if self._sample is None:
            raise ValueError("PosePredictor.at: no odometry sample yet")
        p = self._raw(t)
        if self._offset is ZERO3 or self.blend_s <= 0.0:
            return p
        w = 1.0 - (t - self._t_offset) / self.blend_s
        if w <= 0.0:
            self._offset = ZERO3
            return p
        w = min(w, 1.0)
        o = self._offset
        return (p[0] + w * o[0], p[1] + w * o[1], p[2] + w * o[2])

    def add(self, pose: Vec3, velocity: Vec3, t_rx: float, now: float) -> None:
        """A new sample arrived at ``t_rx``, taken at ``now`` [s] (both on the caller's clock)."""
        prev = self._sample
        old = self.at(now) if prev is not None and self.blend_s > 0.0 and now - prev[2] <= self.tau_max else None
        self._sample = (pose, velocity, t_rx)
        self._offset = ZERO3
        if old is None:  # the first sample, or after a silence: at once
            return
        new = self._raw(now)
        o = (old[0] - new[0], old[1] - new[1], angle_diff(old[2], new[2]))
        if math.hypot(o[0], o[1]) <= BLEND_MAX:  # a larger one is a jump (a restarted plant), not a missed guess
            self._offset, self._t_offset = o, now
