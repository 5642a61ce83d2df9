"""Test doubles shared by the base_host tests: a vectorised planar ray caster (the laser of a test plant)."""

import math

import numpy as np
import pytest

from common.messages import Scan
from common.obstacles import CircleObstacle, WallObstacle


def _ray_circle(ox, oy, dx, dy, cx, cy, r):
    px, py = ox - cx, oy - cy
    b = px * dx + py * dy
    disc = b * b - (px * px + py * py - r * r)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _ray_wall(ox, oy, dx, dy, w: WallObstacle):
    """A wall is a capsule: the segment a-b swept by a disc of radius thickness / 2."""
    ax, ay = w.a
    ex, ey = w.b[0] - ax, w.b[1] - ay
    length = math.hypot(ex, ey)
    ex, ey = ex / length, ey / length
    mx, my = -ey, ex
    h = 0.5 * w.thickness
    t = np.minimum(_ray_circle(ox, oy, dx, dy, ax, ay, h), _ray_circle(ox, oy, dx, dy, *w.b, h))
    dm = dx * mx + dy * my
    om = (ox - ax) * mx + (oy - ay) * my
    for off in (h, -h):
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = (off - om) / dm
            s = (ox + ts * dx - ax) * ex + (oy + ts * dy - ay) * ey
        t = np.minimum(t, np.where((ts > 0) & (s >= 0) & (s <= length), ts, np.inf))
    return t


def raycast(pose, obstacles, n=720, range_max=8.0, noise=0.0, rng=None, angle_min=-math.pi) -> Scan:
    """A scan from the base centre at ``pose`` (x, y, theta): ``n`` rays over a full turn, base-frame angles."""
    x, y, th = pose
    step = 2 * math.pi / n
    w = th + angle_min + step * np.arange(n)
    dx, dy = np.cos(w), np.sin(w)
    t = np.full(n, np.inf)
    for o in obstacles:
        if isinstance(o, CircleObstacle):
            t = np.minimum(t, _ray_circle(x, y, dx, dy, *o.centre, o.radius))
        else:
            t = np.minimum(t, _ray_wall(x, y, dx, dy, o))
    hit = t < range_max
    if noise:
        t = t + noise * (rng or np.random.default_rng(0)).standard_normal(n)
    ranges = np.where(hit, np.clip(t, 0.0, range_max), range_max)
    return Scan(angle_min=angle_min, angle_step=step, ranges=ranges, range_max=range_max)


@pytest.fixture
def cast():
    """The ray caster: ``cast(pose, obstacles, n=720, range_max=8.0, noise=0.0, rng=None)`` -> Scan."""
    return raycast
