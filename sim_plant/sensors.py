"""Sensors of the simulated robot: wheel odometry and the planar 360-degree laser.

(Joint encoders need no model: the plant publishes the integrator's q and dq at 1 kHz.)

Every noise source gets its own seeded ``numpy.random.Generator`` (see :func:`noise_streams`)
so runs are deterministic and the sources are independent.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.errors import ParamError
from common.obstacles import CircleObstacle, Obstacle, WallObstacle
from sim_plant.base import wrap_angle

#: stream indices of :func:`noise_streams`: the odometry's white noise, the laser's range noise, and the sensor
#: realism of docs/sensors.md (odometry velocity noise and slip; laser dropouts, spurious returns, mixed pixels),
#: each on its own stream, so switching realism on leaves the first two streams' draws as they were
ODOM, LASER, ODOM_REAL, LASER_REAL = 0, 1, 2, 3
#: [m] a range jump between neighbouring rays larger than this is an edge (where mixed pixels occur)
MIXED_EDGE_M = 0.1


def noise_streams(seed: int, n: int = 4) -> list[np.random.Generator]:
    """``n`` independent generators from one scenario seed (``SeedSequence(seed).spawn(n)``; child ``i`` is the same
    whatever ``n``)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


SLIP_MIN_SPEED = 0.01  #: [m/s] wheel-slip bursts start only while the base moves faster than this


class OdomRealism(NamedTuple):
    """The odometry's realism of :class:`Odometry` (docs/sensors.md); ``rng`` its own noise stream."""

    noise_v: np.ndarray  #: (3,) [m/s, m/s, rad/s] velocity noise std per base step
    slip_rate: float  #: [1/s]
    slip_size: float  #: [-]
    slip_s: float  #: [s]
    scale_xy: tuple[float, float]  #: [-]
    rng: np.random.Generator

    @property
    def any_noise(self) -> bool:
        return bool(np.any(self.noise_v > 0))

    @property
    def active(self) -> bool:
        return self.any_noise or self.slip_rate > 0 or self.scale_xy != (0.0, 0.0)


class LaserRealism(NamedTuple):
    """The laser's artefacts of :class:`Laser` (docs/sensors.md); ``rng`` their own noise stream."""

    dropout: float  #: [-] share of rays with no return
    spurious: float  #: [-] share of rays with a spurious short return
    mixed: float  #: [-] chance of a mixed pixel at each edge
    rng: np.random.Generator

    @property
    def active(self) -> bool:
        return self.dropout > 0 or self.spurious > 0 or self.mixed > 0


class Odometry:
    """Dead reckoning like wheel encoders: the true motion, distorted, integrated, plus white noise.

    Per base step of ``dt`` [s], with the true world velocity v and heading theta (at mid-step):

    .. math:: d_b = R_z(-\\theta)\\,v\\,dt,\\quad
              \\hat\\theta \\mathrel{+}= \\omega\\,dt + k_\\theta \\|v\\|\\,dt,\\quad
              \\hat p \\mathrel{+}= (1 + k_s)\\,R_z(\\hat\\theta)\\,d_b

    k_s = ``scale_err`` [-] (odometry distance / true distance - 1), k_theta = ``drift_rate``
    [rad/s per m/s] (counter-clockwise heading drift while moving). :meth:`read` adds white noise
    of std ``noise_pos`` [m] and ``noise_theta`` [rad] to the integrated estimate, so the estimate
    wanders away from the truth by about k_s per metre travelled and its heading by k_theta per metre.

    Realism (:class:`OdomRealism`, docs/sensors.md), when given: the body displacement is read as

    .. math:: \tilde d_b = (1 + b)\\,\\mathrm{diag}(1 + k_x, 1 + k_y)\\,d_b + n_v\\,dt,\\quad
              \tilde\\omega = \\omega + n_\\omega

    with (k_x, k_y) = ``scale_xy`` [-] on top of k_s, n_v, n_omega white noise of std ``noise_v``
    [m/s, m/s, rad/s] per step, and b [-] a wheel-slip burst's over-read (|N(0, slip_size^2)|, drawn at
    each burst's start; bursts arrive at ``slip_rate`` [1/s] while the base moves and last ``slip_s`` [s]).
    """

    def __init__(self, pose0: tuple[float, float, float], scale_err: float, drift_rate: float,
                 noise_pos: float, noise_theta: float, rng: np.random.Generator,
                 real: "OdomRealism | None" = None) -> None:
        self.x, self.y, self.theta = (float(v) for v in pose0)
        self.vx = self.vy = self.omega = 0.0
        self.scale_err, self.drift_rate = scale_err, drift_rate
        self.noise_pos, self.noise_theta = noise_pos, noise_theta
        self.rng = rng
        self.real = real if real is not None and real.active else None
        self.distance = 0.0  #: [m] true distance travelled
        self.slip_left = 0.0  #: [s] of the current wheel-slip burst still to run
        self.slip_k = 0.0  #: [-] its over-read
        self.slips = 0  #: wheel-slip bursts so far

    def integrate(self, vx: float, vy: float, omega: float, theta: float, dt: float) -> None:
        """One base step: true world velocity (vx, vy [m/s], omega [rad/s]), true heading ``theta``
        [rad] at the step's start, duration ``dt`` [s]."""
        if self.real is not None:
            self._integrate_real(vx, vy, omega, theta, dt, self.real)
            return
        th = theta + 0.5 * omega * dt
        c, s = math.cos(th), math.sin(th)
        dxb, dyb = (c * vx + s * vy) * dt, (c * vy - s * vx) * dt  # body-frame displacement [m]
        speed = math.hypot(vx, vy)
        dth = (omega + self.drift_rate * speed) * dt
        the = self.theta + 0.5 * dth
        ce, se = math.cos(the), math.sin(the)
        k = 1.0 + self.scale_err
        self.x += k * (ce * dxb - se * dyb)
        self.y += k * (se * dxb + ce * dyb)
        self.theta += dth
        self.distance += speed * dt
        # estimated world velocity: the body velocity seen through the estimated heading
        bx, by = c * vx + s * vy, c * vy - s * vx
        self.vx, self.vy = k * (ce * bx - se * by), k * (se * bx + ce * by)
        self.omega = omega + self.drift_rate * speed

    def _integrate_real(self, vx: float, vy: float, omega: float, theta: float, dt: float,
                        r: "OdomRealism") -> None:
        """:meth:`integrate` with the realism of the class docstring."""
        rng = r.rng
        th = theta + 0.5 * omega * dt
        c, s = math.cos(th), math.sin(th)
        bx, by = c * vx + s * vy, c * vy - s * vx  # true body-frame velocity [m/s]
        speed = math.hypot(vx, vy)
        if self.slip_left <= 0.0 and r.slip_rate > 0.0 and speed > SLIP_MIN_SPEED:
            if rng.random() < r.slip_rate * dt:
                self.slip_left, self.slip_k = r.slip_s, abs(float(rng.standard_normal())) * r.slip_size
                self.slips += 1
        b = 0.0
        if self.slip_left > 0.0:
            b, self.slip_left = self.slip_k, self.slip_left - dt
        n = rng.standard_normal(3) * r.noise_v if r.any_noise else (0.0, 0.0, 0.0)
        k = 1.0 + self.scale_err
        mx = (1.0 + b) * (k + r.scale_xy[0]) * bx + float(n[0])  # body-frame velocity as the wheels read it
        my = (1.0 + b) * (k + r.scale_xy[1]) * by + float(n[1])
        w = omega + self.drift_rate * speed + float(n[2])
        dth = w * dt
        the = self.theta + 0.5 * dth
        ce, se = math.cos(the), math.sin(the)
        self.vx, self.vy = ce * mx - se * my, se * mx + ce * my
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.theta += dth
        self.omega = w
        self.distance += speed * dt

    def read(self) -> tuple[float, float, float, float, float, float]:
        """(x, y [m], theta [rad] in [-pi, pi), vx, vy [m/s], omega [rad/s]) with white noise on the pose."""
        n = self.rng.standard_normal(3)
        return (self.x + self.noise_pos * float(n[0]), self.y + self.noise_pos * float(n[1]),
                wrap_angle(self.theta + self.noise_theta * float(n[2])), self.vx, self.vy, self.omega)


def ray_cast(ox: float, oy: float, dirs: np.ndarray, circles: np.ndarray, segments: np.ndarray,
             range_max: float) -> np.ndarray:
    """Range [m] along each ray from (ox, oy) to the nearest circle or segment; ``range_max`` if none.

    ``dirs``: (n, 2) unit directions (world frame). ``circles``: (m, 3) rows (cx, cy, r) [m]; a ray from
    inside a circle has range 0. ``segments``: (k, 4) rows (px, py, ex, ey): the segment p + s e, s in [0, 1].
    Ray o + t u meets circle c at t = b - sqrt(b^2 - |c - o|^2 + r^2), b = u . (c - o); it meets a
    segment at t = ((p - o) x e) / (u x e) when 0 <= ((p - o) x u) / (u x e) <= 1.
    """
    n = dirs.shape[0]
    best = np.full(n, float(range_max))
    ux, uy = dirs[:, 0], dirs[:, 1]
    if circles.shape[0]:
        dx = circles[:, 0] - ox  # (m,)
        dy = circles[:, 1] - oy
        r = circles[:, 2]
        c0 = dx * dx + dy * dy - r * r  # < 0: origin inside
        b = ux[:, None] * dx[None, :] + uy[:, None] * dy[None, :]  # (n, m)
        disc = b * b - c0[None, :]
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        t = np.where((disc >= 0) & (t >= 0), t, np.inf)
        t = np.where(c0[None, :] < 0, 0.0, t)
        np.minimum(best, t.min(axis=1), out=best)
    if segments.shape[0]:
        px, py = segments[:, 0] - ox, segments[:, 1] - oy
        ex, ey = segments[:, 2], segments[:, 3]
        den = ux[:, None] * ey[None, :] - uy[:, None] * ex[None, :]  # u x e, (n, k)
        pe = (px * ey - py * ex)[None, :]  # (p - o) x e
        pu = px[None, :] * uy[:, None] - py[None, :] * ux[:, None]  # (p - o) x u
        with np.errstate(divide="ignore", invalid="ignore"):
            t = pe / den
            s = pu / den
        ok = (np.abs(den) > 1e-12) & (t >= 0) & (s >= 0) & (s <= 1)
        t = np.where(ok, t, np.inf)
        np.minimum(best, t.min(axis=1), out=best)
    return best


def obstacle_geometry(obstacles: tuple[Obstacle, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The (circles, segments) arrays of :func:`ray_cast` for ``obstacles``.

    A wall is the capsule of :meth:`~common.obstacles.WallObstacle.distance`: its two long sides
    (the axis shifted by +- thickness / 2) and a round cap of radius thickness / 2 at each end.
    """
    circles: list[tuple[float, float, float]] = []
    segments: list[tuple[float, float, float, float]] = []
    for o in obstacles:
        if isinstance(o, CircleObstacle):
            circles.append((o.centre[0], o.centre[1], o.radius))
        elif isinstance(o, WallObstacle):
            (ax, ay), (bx, by), h = o.a, o.b, 0.5 * o.thickness
            ex, ey = bx - ax, by - ay
            L = math.hypot(ex, ey)
            nx, ny = -ey / L * h, ex / L * h
            segments += [(ax + nx, ay + ny, ex, ey), (ax - nx, ay - ny, ex, ey)]
            circles += [(ax, ay, h), (bx, by, h)]
        else:
            raise ParamError(f"unknown obstacle type {type(o).__name__}")
    return np.array(circles, dtype=float).reshape(-1, 3), np.array(segments, dtype=float).reshape(-1, 4)


class Laser:
    """Planar 360-degree laser at the base centre: ``rays`` rays, angle_i = -pi + i 2 pi / rays [rad]
    in the base frame (0 along the base's x axis), ranges [m] with Gaussian noise of std ``noise``,
    clipped to [0, range_max]; a ray without a return reads exactly ``range_max``.

    Artefacts (:class:`LaserRealism`, docs/sensors.md), when given, in this order on the true ranges r_i:

    - mixed pixels: at each edge (|r_i - r_{i+1}| > MIXED_EDGE_M) with chance ``mixed`` one of the two rays
      (either, equally likely) reads r_near + u (r_far - r_near), u ~ U(0, 1) (the beam spot straddles the edge);
    - the Gaussian range noise on every return;
    - spurious short returns: a share ``spurious`` of the rays read U(0, r_i) (dust, a person's leg, a reflection);
    - dropouts: a share ``dropout`` of the rays have no return (dark or specular surface) and read range_max.
    """

    angle_min = -math.pi

    def __init__(self, obstacles: tuple[Obstacle, ...], rays: int, range_max: float, noise: float,
                 rng: np.random.Generator, real: LaserRealism | None = None) -> None:
        if int(rays) != rays or rays < 1:
            raise ParamError(f"Laser: rays must be a positive integer, got {rays!r}")
        self.rays, self.range_max, self.noise, self.rng = int(rays), float(range_max), float(noise), rng
        self.real = real if real is not None and real.active else None
        self.angle_step = 2.0 * math.pi / self.rays
        self.angles = self.angle_min + self.angle_step * np.arange(self.rays)
        self._cos, self._sin = np.cos(self.angles), np.sin(self.angles)  # base-frame ray directions
        self._dirs = np.empty((self.rays, 2))
        self.circles, self.segments = obstacle_geometry(obstacles)

    def true_ranges(self, x: float, y: float, theta: float) -> np.ndarray:
        """Noise-free ranges [m] from the base pose (x, y [m], theta [rad])."""
        c, s = math.cos(theta), math.sin(theta)
        d = self._dirs  # world-frame directions: the base-frame ones rotated by theta
        np.subtract(c * self._cos, s * self._sin, out=d[:, 0])
        np.add(s * self._cos, c * self._sin, out=d[:, 1])
        return ray_cast(x, y, d, self.circles, self.segments, self.range_max)

    def scan(self, x: float, y: float, theta: float) -> np.ndarray:
        """Noisy ranges [m] from the base pose (x, y [m], theta [rad])."""
        r = self.true_ranges(x, y, theta)
        real = self.real
        if real is not None and real.mixed > 0:
            r = mixed_pixels(r, real.mixed, real.rng)
        hit = r < self.range_max
        if self.noise > 0:
            r = r + self.noise * self.rng.standard_normal(self.rays)
        np.clip(r, 0.0, self.range_max, out=r)
        r[~hit] = self.range_max
        if real is not None and (real.spurious > 0 or real.dropout > 0):
            u = real.rng.random(self.rays)
            short = u < real.spurious
            r[short] = real.rng.random(int(short.sum())) * r[short]
            r[(u >= real.spurious) & (u < real.spurious + real.dropout)] = self.range_max
        return r


def mixed_pixels(r: np.ndarray, chance: float, rng: np.random.Generator) -> np.ndarray:
    """The ranges ``r`` [m] (ray order, a full turn) with mixed pixels at edges (:class:`Laser`): a copy."""
    out = r.copy()
    nxt = np.roll(r, -1)
    edges = np.flatnonzero(np.abs(nxt - r) > MIXED_EDGE_M)
    if edges.size == 0:
        return out
    pick = edges[rng.random(edges.size) < chance]
    if pick.size == 0:
        return out
    u = rng.random(pick.size)
    which = np.where(rng.random(pick.size) < 0.5, pick, (pick + 1) % r.size)
    near, far = np.minimum(r[pick], nxt[pick]), np.maximum(r[pick], nxt[pick])
    out[which] = near + u * (far - near)
    return out
