"""Laser perception: from a planar scan to the closest point of each obstacle (docs/method.md, "Obstacle avoidance").

A :class:`~common.messages.Scan` holds ``ranges`` [m] of rays at angles
``angle_min + i angle_step`` [rad] in the base frame (angle 0 along the base's x axis, counter-
clockwise positive), measured from the base centre (the odometry pose's point); a range of at
least ``range_max`` means no return. The steps, all vectorised numpy:

1. range filtering: a return counts when ``B.range_min <= r < range_max`` (closer ones are
   self-hits of the robot's own body);
   with ``B.isolated_filter``, a return is kept only where at least ``SUPPORT_MIN`` (2) of the rays within
   ``SUPPORT_RAYS`` (2) of it have a return within ``B.cluster_gap`` of it (:func:`supported`). A real surface
   up to 8 m away puts its neighbouring rays within 14 cm of each other (0.5-degree steps), so each of its returns
   has two such neighbours, one dropout between them or not, and at its edge the two inside it. A spurious short
   return (dust, a reflection: docs/sensors.md) lands at a random range on its own ray, and its neighbours are
   nowhere near it. A pair of them on neighbouring rays confirm each other once each: not enough. Without the
   filter, two spurious returns within ``cluster_gap`` of each other, however many rays apart, make a cluster,
   and one a few centimetres from the base centre is the strongest obstacle the field can see. In
   ``tracking-realistic`` that happened a few base ticks a run, and each time the base jolted and the gripper
   error spiked to 10 to 17 mm (docs/sensors.md, "What the base's obstacle perception assumes"). The filter also drops
   an object that only two rays see (a 0.1 m post more than 4 to 6 m away), which is far outside any field's reach.
   ``paper.toml``: off (the paper's laser is ideal). On an ideal scan the filter moves no closest point of an
   obstacle within 1.2 m, twice the field's reach; it drops only returns at the far end of a surface seen at
   grazing incidence, whose neighbours are more than ``cluster_gap`` apart (farther off, at 3 m, that can move a
   small grazing cluster's closest point by a few centimetres). ``tracking`` is unchanged to the last digit;
2. clustering: consecutive returns (in ray order, skipping rays without return) belong to one
   obstacle while the Euclidean gap between them is at most ``B.cluster_gap`` [m]; a scan covering
   the full revolution wraps around (the last cluster and the first one merge across +-pi);
   clusters of fewer than ``B.min_cluster_points`` returns are noise and dropped;
3. closest point of each cluster. Near it the range is flat in angle (second order), so with range
   noise the single shortest return r_min lies centimetres to the side of the true closest point
   (p95 3 cm for a disc, 6 cm for a wall, at 0.1 to 0.6 m with 5 mm noise). Instead: its *bearing*
   is the mean bearing of the returns within ``B.closest_band`` of r_min, weighted by a triangle
   kernel (1 at r_min, 0 at r_min + band): for a disc, and for a wall away from its ends, those
   returns form an arc symmetric about the true closest point (p95 error 6 mm for a disc, 9 mm
   for a wall). Its *distance* is the mean range of the returns within +-WINDOW_RAYS rays of that
   bearing (unbiased, noise / sqrt(5); the shortest return alone is about 1.5 sigma short). Near a
   wall's end the arc is one-sided (the cap is far more curved than the face) and the bearing
   leans towards the face: up to about 7 % of the distance (4 degrees), even without noise;
   ``closest_band`` 0 gives the plain shortest return (exact without noise, poor with it).
   Obstacles are ordered by r_min. Base frame first, then the world frame with the odometry pose:
   ``p = (x, y) + Rz(theta) r_base``.

The nearest cluster drives the obstacle field. Its offset ``r_ob`` from the base centre (world axes,
Rz(theta) r_base) does not depend on the odometry *position*, only on its heading, so odometry
drift does not move the obstacle relative to the base: ``p_o = (x, y) + r_ob``, and the base node
evaluates the field on ``-r_ob`` directly (base centre at the origin, obstacle at r_ob).

A malformed scan (no rays, ranges not a vector of finite numbers, angle_step zero, more rays than
one revolution holds, range_max <= 0) gives no obstacle and a ``fault`` string; it never raises.
A well-formed scan without returns is no obstacle and no fault.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.messages import Scan
from common.params import BaseParams

TWO_PI = 2.0 * math.pi
#: [-] half-width, in rays, of the window whose mean range is an obstacle's distance
WINDOW_RAYS = 2
#: [-] a return is confirmed by returns on rays at most this many rays away (:func:`supported`): 2, so that one
#: dropout between two rays of a surface (docs/sensors.md) does not isolate them
SUPPORT_RAYS = 2
#: [-] confirmations a return needs: 2, so that two spurious returns on neighbouring rays do not keep each other
SUPPORT_MIN = 2


class Perception(NamedTuple):
    """What one scan shows. World frame [m]; ``r_ob``, ``p_o`` are None and ``d`` inf without obstacle."""

    r_ob: np.ndarray | None  #: (2,) nearest obstacle's closest point relative to the base centre, world axes [m]
    p_o: np.ndarray | None  #: (2,) that point in the world [m]
    d: float  #: [m] its distance from the base centre
    points: np.ndarray  #: (k, 2) closest point of every obstacle (cluster), world [m], nearest first
    sizes: np.ndarray  #: (k,) returns per cluster, same order
    fault: str = ""  #: why the scan was refused ("" when it was not)


def _none(fault: str = "") -> Perception:
    return Perception(None, None, math.inf, np.zeros((0, 2)), np.zeros(0, dtype=int), fault)


def scan_fault(scan: Scan) -> str:
    """'' for a well-formed scan, else why not: type, shape, empty, nonfinite, angles or range_max."""
    try:
        r = np.asarray(scan.ranges, dtype=float)
        header = (float(scan.angle_min), float(scan.angle_step), float(scan.range_max))
    except (TypeError, ValueError):
        return "type"
    if r.ndim != 1:
        return "shape"
    if r.size == 0:
        return "empty"
    if not all(math.isfinite(h) for h in header) or not np.all(np.isfinite(r)):
        return "nonfinite"
    step = abs(header[1])
    if step == 0.0 or r.size * step > TWO_PI + 0.5 * step:
        return "angles"  # no angular resolution, or more rays than one revolution holds
    if not header[2] > 0.0:
        return "range_max"
    return ""


def supported(x: np.ndarray, y: np.ndarray, ok: np.ndarray, gap: float, full_turn: bool,
              reach: int = SUPPORT_RAYS, need: int = SUPPORT_MIN) -> np.ndarray:
    """Which returns their neighbours confirm (module docstring, 1): ``x``, ``y`` [m] the points of every ray
    (ray order, base frame), ``ok`` which rays have a return; True where at least ``need`` rays j with
    1 <= |i - j| <= ``reach`` (wrapping round a ``full_turn``) have a return within ``gap`` [m] of return i."""
    n = x.size
    out = np.zeros(n, dtype=int)
    for k in range(1, reach + 1):
        if k >= n:
            break
        for sh in (k, -k):
            xj, yj, okj = np.roll(x, sh), np.roll(y, sh), np.roll(ok, sh)
            if not full_turn:  # no neighbour across the ends of a partial scan
                if sh > 0:
                    okj[:sh] = False
                else:
                    okj[sh:] = False
            out += okj & (np.hypot(x - xj, y - yj) <= gap)
    return (out >= need) & ok


def perceive(scan: Scan, pose: tuple[float, float, float] | np.ndarray, B: BaseParams) -> Perception:
    """Obstacles of ``scan`` seen from base ``pose`` = (x, y, theta) [m, m, rad] (module docstring)."""
    fault = scan_fault(scan)
    if fault:
        return _none(fault)
    r = np.asarray(scan.ranges, dtype=float)
    n = r.size
    step = float(scan.angle_step)
    ok = (r >= B.range_min) & (r < float(scan.range_max))
    if not ok.any():
        return _none()
    full_turn = n * abs(step) >= TWO_PI - 0.5 * abs(step)
    a_all = float(scan.angle_min) + step * np.arange(n)  # every ray's angle and point, once
    c_all, s_all = np.cos(a_all), np.sin(a_all)
    x_all, y_all = r * c_all, r * s_all
    if B.isolated_filter:
        ok = supported(x_all, y_all, ok, B.cluster_gap, full_turn)
    valid = np.flatnonzero(ok)
    if valid.size == 0:
        return _none()
    rv, a, ca, sa = r[valid], a_all[valid], c_all[valid], s_all[valid]
    xb, yb = x_all[valid], y_all[valid]
    # 2. clusters of consecutive returns
    breaks = np.hypot(np.diff(xb), np.diff(yb)) > B.cluster_gap
    labels = np.concatenate(([0], np.cumsum(breaks)))
    k = int(labels[-1]) + 1
    if full_turn and k > 1 and math.hypot(xb[-1] - xb[0], yb[-1] - yb[0]) <= B.cluster_gap:
        labels[labels == k - 1] = 0
        k -= 1
    sizes = np.bincount(labels, minlength=k)
    # 3. closest point of each cluster: shortest range, mean direction of the returns within the band
    r_min = np.full(k, np.inf)
    np.minimum.at(r_min, labels, rv)
    keep = np.flatnonzero(sizes >= B.min_cluster_points)
    if keep.size == 0:
        return _none()
    keep = keep[np.argsort(r_min[keep], kind="stable")]
    w = np.maximum(0.0, 1.0 - (rv - r_min[labels]) / max(B.closest_band, 1e-9))  # triangle kernel
    alpha = np.arctan2(np.bincount(labels, weights=w * sa, minlength=k),
                       np.bincount(labels, weights=w * ca, minlength=k))
    # distance: mean range of the returns within +-WINDOW_RAYS rays of that direction (noise / sqrt(5))
    near = np.abs(np.remainder(a - alpha[labels] + math.pi, TWO_PI) - math.pi) <= (WINDOW_RAYS + 0.5) * abs(step)
    cnt = np.bincount(labels, weights=near, minlength=k)
    r_win = np.bincount(labels, weights=np.where(near, rv, 0.0), minlength=k) / np.maximum(cnt, 1.0)
    d = np.where(cnt > 0, r_win, r_min)[keep]
    sizes = sizes[keep]
    cx, cy = d * np.cos(alpha[keep]), d * np.sin(alpha[keep])  # base frame
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    ox, oy = c * cx - s * cy, s * cx + c * cy  # world axes, relative to the base centre
    points = np.column_stack((ox + x, oy + y))
    return Perception(np.array([ox[0], oy[0]]), points[0].copy(), float(d[0]), points, sizes)
