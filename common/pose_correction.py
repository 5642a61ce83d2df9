"""The laser localisation's correction of the odometry, as the arm and the base use it.

``base/pose_est`` carries the filtered pose est = (x, y, theta) together with the odometry pose o it belongs to.
The correction is the rigid transform T = est * o^-1 (the map frame seen from the odometry frame):

.. math:: T_\\theta = \\theta_{est} - \\theta_o,\\qquad T_p = p_{est} - R(T_\\theta)\\, p_o

and the corrected pose of any odometry pose o' is T * o' = (R(T_theta) p_o' + T_p, theta_o' + T_theta). The
drift it removes changes slowly, so T is applied to the receiver's own, fresher odometry (and to the pose the
tracking controller's predictor gives between samples, ``common.estimator``).

:class:`Correction` keeps the last accepted T. Rules, one place for both processes:

- no correction yet, or the last one older than ``stale_s`` [s] (receiver's clock): the raw odometry
  (``apply`` returns it unchanged and ``raw`` is True; the caller counts it);
- a new T that moves the pose (at the message's odometry pose) by more than ``jump_m`` [m] or ``jump_rad``
  [rad] relative to the last accepted T is refused (``offer`` returns False; the caller counts it); the first
  T is judged against the identity (the raw odometry), with the gate widened by ``first`` = (m, rad): the
  localisation's start search (``LocalisationParams.start_search``), whose first estimate may lie that far off;
- a non-finite estimate is refused the same way.
"""

from __future__ import annotations

import math

from common.messages import PoseEst

Pose = tuple[float, float, float]


def wrap(a: float) -> float:
    """``a`` [rad] wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def correction(est: Pose, odom: Pose) -> Pose:
    """T = est * odom^-1 (module docstring) as (T_x, T_y [m], T_theta [rad])."""
    th = wrap(est[2] - odom[2])
    c, s = math.cos(th), math.sin(th)
    return (est[0] - (c * odom[0] - s * odom[1]), est[1] - (s * odom[0] + c * odom[1]), th)


def corrected(T: Pose, odom: Pose) -> Pose:
    """T * odom: the corrected pose of the odometry pose ``odom``."""
    c, s = math.cos(T[2]), math.sin(T[2])
    return (c * odom[0] - s * odom[1] + T[0], s * odom[0] + c * odom[1] + T[1], odom[2] + T[2])


class Correction:
    """The last accepted correction and the stale / jump rules of the module docstring."""

    IDENTITY: Pose = (0.0, 0.0, 0.0)

    def __init__(self, stale_s: float, jump_m: float, jump_rad: float,
                 first: tuple[float, float] = (0.0, 0.0)) -> None:
        self.stale_s, self.jump_m, self.jump_rad = stale_s, jump_m, jump_rad
        self.first = (float(first[0]), float(first[1]))  #: [m, rad] widening of the gate for the first T
        self.T: Pose = self.IDENTITY
        self.t_rx: float | None = None  #: [s] receiver-clock time of the last accepted correction

    def offer(self, msg: PoseEst, t_rx: float) -> bool:
        """Take ``msg`` (received at ``t_rx`` [s]) unless it moves the pose by more than the gate (judged at the
        message's own odometry pose: est against the last accepted T applied to it); True taken, False refused."""
        vals = (msg.x, msg.y, msg.theta, msg.odom_x, msg.odom_y, msg.odom_theta)
        if not all(math.isfinite(v) for v in vals):
            return False
        T = correction(vals[:3], vals[3:])
        base = self.T if self.t_rx is not None else self.IDENTITY
        wm, wr = (0.0, 0.0) if self.t_rx is not None else self.first
        a, b = corrected(base, vals[3:]), vals[:3]
        if (math.hypot(b[0] - a[0], b[1] - a[1]) > self.jump_m + wm
                or abs(wrap(b[2] - a[2])) > self.jump_rad + wr):
            return False
        self.T, self.t_rx = T, t_rx
        return True

    def reset(self) -> None:
        """Forget the accepted correction (a new world: the plant restarted): raw odometry until the next one, judged
        as the first."""
        self.T, self.t_rx = self.IDENTITY, None

    def raw(self, now: float) -> bool:
        """Whether the correction is missing or stale at ``now`` [s]: the raw odometry is used."""
        return self.t_rx is None or now - self.t_rx > self.stale_s

    def apply(self, pose: Pose, now: float) -> Pose:
        """The corrected ``pose``, or ``pose`` itself when :meth:`raw`."""
        return pose if self.raw(now) else corrected(self.T, pose)
