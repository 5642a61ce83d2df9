"""Geometry of the telemetry scene and of the derived metrics: pure, vectorised over samples.

Frames (:mod:`common.frames`): world z = 0 is shoulder height; r_b, the arm's joint-1 axis at shoulder height,
is :func:`common.frames.base_positions` of the base poses, and the reference-base distances are
:math:`\\|\\tilde r_{dgb}\\|` (cylindrical, xy only) and :math:`\\|r_{dgb}\\|` (spherical) with
:math:`r_{dgb} = r_{dg} - r_b`. For drawing, the floor is one pedestal height (0.672 m, docs/robot.md, "Puma 560")
below the shoulder; obstacles, their field circles,
the base footprint and the laser points are drawn on the floor.
"""

from __future__ import annotations

import math

import numpy as np

from common.obstacles import CircleObstacle, Obstacle, WallObstacle

PEDESTAL = 0.672  #: [m] shoulder height above the floor (docs/robot.md, joint 1 "0.672 pedestal")
FLOOR_Z = -PEDESTAL  #: [m] world z of the floor


def ref_base_distances(r_dg: np.ndarray, rb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(||r~_dgb||, ||r_dgb||) [m]: cylindrical and spherical distance of the reference from the base, per row."""
    d = np.atleast_2d(r_dg) - np.atleast_2d(rb)
    cyl = np.hypot(d[:, 0], d[:, 1])
    return cyl, np.sqrt(cyl * cyl + d[:, 2] * d[:, 2])


def circle(centre: tuple[float, float], radius: float, n: int = 96) -> np.ndarray:
    """(n + 1, 2) closed polygon [m] of a circle."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def outline(obstacle: Obstacle, margin: float, n: int = 96) -> np.ndarray:
    """Closed planar contour [m], (m, 2), of the points at distance ``margin`` [m] from the obstacle's surface.

    ``margin = 0`` is the obstacle itself; ``R_L`` and ``R_U`` give its field circles (docs/method.md,
    "Obstacle avoidance": the field is measured from the closest point of the obstacle).
    A wall's contour is a stadium around its axis.
    """
    if isinstance(obstacle, CircleObstacle):
        return circle(obstacle.centre, obstacle.radius + margin, n)
    if isinstance(obstacle, WallObstacle):
        a, b = np.asarray(obstacle.a, dtype=float), np.asarray(obstacle.b, dtype=float)
        r = 0.5 * obstacle.thickness + margin
        phi = math.atan2(b[1] - a[1], b[0] - a[0])
        k = max(n // 2, 8)
        arc_b = phi - math.pi / 2 + np.linspace(0.0, math.pi, k)
        arc_a = phi + math.pi / 2 + np.linspace(0.0, math.pi, k)
        pts = np.vstack([b + r * np.column_stack([np.cos(arc_b), np.sin(arc_b)]),
                         a + r * np.column_stack([np.cos(arc_a), np.sin(arc_a)])])
        return np.vstack([pts, pts[:1]])
    raise TypeError(f"unknown obstacle type {type(obstacle).__name__}")


def scan_points(angle_min: float, angle_step: float, ranges: np.ndarray, range_max: float,
                pose: np.ndarray, z: float = FLOOR_Z) -> np.ndarray:
    """Laser returns in the world [m], (m, 3): rays at base-frame angles from the base centre ``pose``.

    Rays at ``range_max`` (no return) are left out.
    """
    r = np.asarray(ranges, dtype=float)
    hit = r < range_max
    ang = pose[2] + angle_min + angle_step * np.flatnonzero(hit)
    rr = r[hit]
    return np.column_stack([pose[0] + rr * np.cos(ang), pose[1] + rr * np.sin(ang), np.full(len(rr), z)])


def on_floor(xy: np.ndarray, z: float = FLOOR_Z) -> np.ndarray:
    """Planar points (m, 2) lifted to 3-D at height ``z`` [m]."""
    return np.column_stack([xy, np.full(len(xy), z)])


def label_points(outlines: list[np.ndarray]) -> list[np.ndarray]:
    """Where the labels of an obstacle's contours go [m], one planar point per contour of ``outlines`` (the
    obstacle's own, then its field circles R_L, R_U, each (m, 2) as :func:`outline` gives): the first at its
    contour's lowest y (the near side for a camera at -y), the others at their contour's largest x. Concentric
    contours' rightmost points lie apart by the difference of their margins, so no two labels share a place."""
    first, *rest = outlines
    return [first[np.argmin(first[:, 1])]] + [c[np.argmax(c[:, 0])] for c in rest]
