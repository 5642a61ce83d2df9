"""Extended Kalman filter over the base pose, odometry as the motion model, laser landmarks as measurements.

State x = (x, y, theta, b_s, b_theta): the pose [m, m, rad] in the world, and the odometry's two systematic
errors, estimated on line (an augmented Kalman filter, the usual way to calibrate odometry as it runs):
b_s [-] its scale error (odometry distance / true distance - 1) and b_theta [rad/m] its heading drift per
metre travelled. One point landmark leaves a rotation of the whole trajectory about it unobservable; a
heading drift that grows with distance is not such a rotation, so b_theta is observable, and with it the
heading, wherever the base moves relative to the landmark.

Motion (an odometry increment u = (dx, dy, dtheta): the motion between two odometry poses in the frame of
the first, d = |(dx, dy)|; :func:`motion`):

.. math:: p' = p + (1 - b_s) R(\\theta) (dx, dy)^T,\\quad \\theta' = \\theta + d\\theta - b_\\theta d,\\quad
          b' = b

    P' = F P F^T + G Q G^T + Q_b,   F = df/dx,  G = df/du,
    Q = diag(q_p, q_p, s_th^2 + (q_th d)^2),  q_p = s_0^2 + (q_s d)^2 + r_s^2 d,  Q_b = diag(0, 0, 0, w_s d, w_th d)^2

with s_0 [m], s_th [rad] the odometry's random walk per increment (its velocity noise integrated over one),
q_s [-], q_th [rad/m] the unmodelled error per metre, r_s [m/sqrt(m)] a random walk of the position per metre
travelled (wheel slip: bursts of over-read, which add up like a random walk in the distance), w_s, w_th the random
walk of the systematic errors per metre.

The odometry's read noise (white noise on each pose it reports, o_pos [m], o_th [rad]) is not integrated: the
increments between two reads telescope, so it never accumulates in the state. Modelled as process noise it would
grow the heading's variance with every increment and let the landmark fits turn the heading, which one point
landmark does not see (the rotation about it); it is a measurement error instead, the offset of the pose the
filter predicts from the odometry's read at that instant, added to each measurement's noise:
R' = R + H diag(o_pos^2, o_pos^2, o_th^2) H^T (:func:`read_noise`). The terms are ``[localisation]`` keys
(``odom_walk`` = (s_0, s_th), ``odom_slip`` = r_s, ``odom_read`` = (o_pos, o_th); ``base_host.localisation.ekf_noise``),
their values and the measurements behind them in docs/sensors.md, "Localisation under realistic odometry".

Measurement (``base_host.landmarks``: z = h(x) + v, v ~ N(0, R)):

.. math:: \\nu = z - h(x),\\quad S = H P H^T + R,\\quad K = P H^T S^{-1},\\quad
          x \\leftarrow x + K \\nu,\\quad P \\leftarrow (I - K H) P (I - K H)^T + K R K^T

(the Joseph form keeps P symmetric and positive). A circle's centre: h = R(-theta) (c - p); a wall's face:
h = (rho, alpha) = (d_n - h_w - n . p, phi_n - theta). Without a landmark the filter only predicts
(coasts): its pose follows the odometry exactly and its covariance grows. Nothing non-finite ever enters the
state: an update whose result is not finite, or whose S is singular, is refused (``update`` returns False).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from base_host.landmarks import wrap


@dataclass(frozen=True, slots=True)
class EkfNoise:
    """Noise model of :class:`PoseEkf` (module docstring)."""

    s_0: float = 0.0002  #: [m] odometry random walk per increment (position)
    s_th: float = 0.0002  #: [rad] odometry random walk per increment (heading)
    q_s: float = 0.003  #: [-] unmodelled odometry error per metre
    q_th: float = 0.001  #: [rad/m] unmodelled heading error per metre
    w_s: float = 0.0005  #: [1/sqrt(m)] random walk of b_s per metre
    w_th: float = 0.0002  #: [rad/m/sqrt(m)] random walk of b_theta per metre
    p0_pos: float = 0.002  #: [m] initial pose std
    p0_th: float = 0.002  #: [rad] initial heading std
    p0_s: float = 0.01  #: [-] initial std of b_s
    p0_bth: float = 0.005  #: [rad/m] initial std of b_theta
    r_s: float = 0.0  #: [m/sqrt(m)] random walk of the position per metre travelled (wheel slip)
    o_pos: float = 0.0  #: [m] the odometry's read noise on its position (not integrated: in each measurement's R)
    o_th: float = 0.0  #: [rad] the same on its heading


def motion(x: np.ndarray, u: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x' = f(x, u) of the module docstring ("Motion") and its Jacobians F = df/dx (5, 5), G = df/du (5, 3), for the
    state ``x`` = (x, y, theta, b_s, b_theta) and the increment ``u`` = (dx, dy, dtheta) [m, m, rad]:

    .. math:: p' = p + (1 - b_s) R(\\theta) (dx, dy)^T,\\quad \\theta' = \\theta + d\\theta - b_\\theta d
    """
    dx, dy, dth = u
    x0, y0, th, bs, bth = (float(v) for v in x)
    d = math.hypot(dx, dy)
    c, s = math.cos(th), math.sin(th)
    k = 1.0 - bs
    wx, wy = c * dx - s * dy, s * dx + c * dy  # R(theta) (dx, dy)
    x2 = np.array([x0 + k * wx, y0 + k * wy, th + dth - bth * d, bs, bth])
    F = np.eye(5)
    F[0, 2], F[1, 2] = -k * wy, k * wx
    F[0, 3], F[1, 3] = -wx, -wy
    F[2, 4] = -d
    G = np.zeros((5, 3))
    G[0, 0], G[0, 1], G[1, 0], G[1, 1] = k * c, -k * s, k * s, k * c
    G[2, 2] = 1.0
    return x2, F, G


def read_noise(H: np.ndarray, o_pos: float, o_th: float) -> np.ndarray:
    """H diag(o_pos^2, o_pos^2, o_th^2) H^T: the odometry's read noise (module docstring) as seen by a measurement
    with pose Jacobian ``H`` (m, 3); o_pos [m], o_th [rad]."""
    return (H * np.array([o_pos**2, o_pos**2, o_th**2])) @ H.T


class PoseEkf:
    """The filter of the module docstring; ``x`` (5,), ``P`` (5, 5)."""

    def __init__(self, pose0: tuple[float, float, float], noise: EkfNoise = EkfNoise()) -> None:
        self.noise = noise
        self.x = np.array([float(pose0[0]), float(pose0[1]), float(pose0[2]), 0.0, 0.0])
        self.P = np.diag([noise.p0_pos, noise.p0_pos, noise.p0_th, noise.p0_s, noise.p0_bth]) ** 2

    @property
    def pose(self) -> np.ndarray:
        """(x, y, theta) [m, m, rad]."""
        return self.x[:3].copy()

    def reset_pose(self, pose: np.ndarray, std: tuple[float, float]) -> None:
        """Set the pose (x, y, theta) from a global localisation, with std (``std[0]`` [m] per axis, ``std[1]``
        [rad]) and no correlation with the drift terms, which keep their estimate and uncertainty."""
        self.x[:3] = np.asarray(pose, dtype=float)[:3]
        self.x[2] = wrap(float(self.x[2]))
        self.P[:3, :] = 0.0
        self.P[:, :3] = 0.0
        self.P[:3, :3] = np.diag([std[0], std[0], std[1]]) ** 2

    def predict(self, u: tuple[float, float, float]) -> None:
        """Motion by the odometry increment ``u`` = (dx, dy, dtheta) [m, m, rad] (module docstring)."""
        dx, dy, dth = (float(v) for v in u)
        if not all(math.isfinite(v) for v in (dx, dy, dth)):
            return
        nz = self.noise
        d = math.hypot(dx, dy)
        self.x, F, G = motion(self.x, (dx, dy, dth))
        q_p = nz.s_0**2 + (nz.q_s * d) ** 2 + nz.r_s**2 * d
        Q = np.diag([q_p, q_p, nz.s_th**2 + (nz.q_th * d) ** 2])
        Qb = np.diag([0.0, 0.0, 0.0, nz.w_s**2 * d, nz.w_th**2 * d])
        self.P = F @ self.P @ F.T + G @ Q @ G.T + Qb
        self.P = 0.5 * (self.P + self.P.T)

    def update(self, nu: np.ndarray, H3: np.ndarray, R: np.ndarray) -> bool:
        """Fuse a measurement with innovation ``nu`` (m,), pose Jacobian ``H3`` (m, 3), noise ``R`` (m, m);
        False (state unchanged) when S is singular or the result is not finite."""
        n = self.x.shape[0]
        H = np.zeros((H3.shape[0], n))
        H[:, :3] = H3
        S = H @ self.P @ H.T + R
        try:
            K = np.linalg.solve(S, H @ self.P).T
        except np.linalg.LinAlgError:
            return False
        x = self.x + K @ nu
        IKH = np.eye(n) - K @ H
        P = IKH @ self.P @ IKH.T + K @ R @ K.T
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            return False
        x[2] = wrap(float(x[2]))
        self.x, self.P = x, 0.5 * (P + P.T)
        return True


def increment(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """u = a^-1 * b: the motion from pose ``a`` to pose ``b`` in the frame of ``a`` (dx, dy [m], dtheta [rad])."""
    c, s = math.cos(a[2]), math.sin(a[2])
    ex, ey = b[0] - a[0], b[1] - a[1]
    return (c * ex + s * ey, -s * ex + c * ey, wrap(b[2] - a[2]))
