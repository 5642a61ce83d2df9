"""The base's two reactive behaviours (docs/method.md, "Base control").

Pure functions of the geometry and :class:`~common.params.PaperParams`; no I/O, no clock.
Vectors are world-frame. Velocities are planar (vx, vy) [m/s]: the paper commands the
base's translation only.

Arm coordination (Figure 3) keeps the desired gripper r_dg at a good distance from the
base r_b; obstacle avoidance is a repulsive field around the closest point p_o of the
nearest obstacle. Both are bounded by the same V_max, which is what makes the
arbitration (``base_host.arbitration``) safe within R_L of an obstacle.
"""

from __future__ import annotations

import math

import numpy as np

from common.params import PaperParams

#: [m] below this a distance has no direction (base on the joint-1 axis of r_dg, or on the obstacle)
MIN_DIST = 1e-12


def sat(x: float) -> float:
    """sat(x) = min(max(x, 0), 1) [-]."""
    return min(max(x, 0.0), 1.0)


def arm_gain(d_sph: float, d_cyl: float, P: PaperParams) -> float:
    """Signed gain [-] of the arm coordination, in [-1, 1] (docs/method.md, Figure 3).

    .. math::

        g = \\mathrm{sat}\\Big(\\frac{d_{sph} - R_{UG}}{R_{UA} - R_{UG}}\\Big)
          - \\mathrm{sat}\\Big(\\frac{R_{LG} - d_{cyl}}{R_{LG} - R_{LA}}\\Big)

    with d_sph = ||r_dgb|| [m] (spherical, upper bounds) and d_cyl = ||r~_dgb|| [m]
    (cylindrical, lower bounds). g > 0 approaches, g < 0 backs off, g = 0 in the dead zone
    (d_cyl >= R_LG and d_sph <= R_UG); |g| = 1 outside (R_LA, R_UA).

    Under the height restriction |z_dg| <= sqrt(R_UG^2 - R_LG^2) at most one of the two terms
    is non-zero (d_sph > R_UG implies d_cyl > R_LG), so this is exactly the paper's piecewise
    law. If the restriction is broken and both hold at once, the paper's law is undefined; this
    form superposes the two requests (never more than full speed either way): the base settles
    at the horizontal distance where the over-stretch and the axis-proximity gains balance,
    instead of chattering between an approach and a back-off. g is continuous in (d_sph, d_cyl)
    and, along d_sph = d_cyl = d (z = 0), non-decreasing in d.
    """
    approach = sat((d_sph - P.R_UG) / (P.R_UA - P.R_UG))
    back_off = sat((P.R_LG - d_cyl) / (P.R_LG - P.R_LA))
    return approach - back_off


def arm_coordination(r_dgb: np.ndarray, P: PaperParams) -> np.ndarray:
    """Arm-coordination velocity v_ba = V_max g(d_sph, d_cyl) u [m/s], shape (2,).

    .. math::

        u = \\tilde r_{dgb} / d_{cyl}, \\qquad v_{ba} = V_{max}\\, g\\, u

    ``r_dgb`` = r_dg - r_b [m], (x, y, z) or (x, y); the gain g is :func:`arm_gain`; the
    direction is the horizontal projection r~_dgb (the base can only move in the plane).
    When d_cyl < MIN_DIST (r_dg on the joint-1 axis) u is undefined and v_ba = 0: there is no
    preferred way to back off. The arm never asks for it (its reference stops at d_cyl = R_min,
    docs/method.md "Coordination factor"), and any base motion makes d_cyl > 0 again.
    ||v_ba|| <= V_max always.
    """
    x, y = float(r_dgb[0]), float(r_dgb[1])
    z = float(r_dgb[2]) if len(r_dgb) > 2 else 0.0
    d_cyl = math.hypot(x, y)
    if d_cyl < MIN_DIST:
        return np.zeros(2)
    g = arm_gain(math.sqrt(d_cyl * d_cyl + z * z), d_cyl, P)
    if g == 0.0:
        return np.zeros(2)
    k = P.V_max * g / d_cyl
    return np.array([k * x, k * y])


def obstacle_gain(d: float, P: PaperParams) -> float:
    """Gain [-] of the obstacle field, in [0, 1]: sat((R_U - d) / (R_U - R_L)) for distance d [m].

    1 inside R_L, falling linearly to 0 at R_U, 0 outside; continuous and non-increasing in d.
    """
    return sat((P.R_U - d) / (P.R_U - P.R_L))


def obstacle_avoidance(r_b: np.ndarray, p_o: np.ndarray | None, P: PaperParams) -> np.ndarray:
    """Obstacle-avoidance velocity v_bo [m/s], shape (2,), away from the obstacle's closest point.

    .. math::

        d = \\|r_b - p_o\\|, \\quad n = (r_b - p_o) / d, \\quad
        v_{bo} = V_{max}\\, \\mathrm{sat}\\Big(\\frac{R_U - d}{R_U - R_L}\\Big)\\, n

    ``r_b`` [m] is the base position and ``p_o`` [m] the closest point of the nearest obstacle
    (planar: only x, y are used). The same law serves small obstacles (radial field) and walls
    (field normal to the closest point). ``p_o`` None (nothing sensed) gives zero. When
    d < MIN_DIST (the base *at* the closest point: contact) n is undefined and v_bo = 0; laser
    perception never reports such a point (returns below ``BaseParams.range_min`` are discarded).
    """
    if p_o is None:
        return np.zeros(2)
    nx, ny = float(r_b[0]) - float(p_o[0]), float(r_b[1]) - float(p_o[1])
    d = math.hypot(nx, ny)
    if d < MIN_DIST:
        return np.zeros(2)
    g = obstacle_gain(d, P)
    if g == 0.0:
        return np.zeros(2)
    k = P.V_max * g / d
    return np.array([k * nx, k * ny])
