"""Heading control: the base turns so the reference stays inside joint 1's sector.

The paper's base translates only (omega = 0) and its coordination treats the arm's reach as an annulus
round the joint-1 axis (R_min .. R_max). The Puma 560's joint 1 spans only q1 in [-160, +160] degrees, so
a reference that sweeps round the base winds joint 1 into a limit and then lies across the 40 degree
sector behind the shoulder that joint 1 cannot cross; the arm's IK refuses it for ever while the base,
the reference being in its dead zone, stands still. The XR4000 also turns: this behaviour commands its
turn rate omega so that the reference's bearing stays well inside the sector the arm can reach.

**Joint-1 angle of the reference (from the one arm model).** The Puma places its wrist centre at cylindrical
distance rho >= d3 (the shoulder offset, ``common.puma560``) and bearing phi with joint 1 at
q1 = phi + asin(d3 / rho), on the forward shoulder branch: the branch the arm starts on (the IK from
``rt_arm.ik.Q_HOME``) and keeps (the IK answers nearest the previous set-points and refuses jumps); the
backward branch is mostly excluded by joints 2 and 3's limits. With phi = atan2(r~_dgb) - theta - mount_yaw the
reference's bearing in the arm's base frame, the joint angle it needs is taken on the side the arm is on, i.e.
measured from the joint angle q1_g of the arm's own gripper estimate (``GripperRef.r_g``) the short way round::

    q1_ref = phi_ref + asin(d3 / rho_ref),   q1_g = phi_g + asin(d3 / rho_g),   q = q1_g + wrap(q1_ref - q1_g)

A reference across the blocked sector from a wound arm (say bearing +149 deg, arm at q1 = -160 deg) so reads
q = -199 deg, beyond the limit the arm is wound towards, and the base turns the way that brings it back round
the *front* (the arm's side), not the short way across the sector.

**Law.** With q1_max = 160 deg (``common.puma560.Q_LIMITS``), the turn rate ramps from the dead band
|q| <= q_G to the full rate at |q| >= q_A::

    q_A = q1_max - B.heading_margin,   q_G = q_A - B.heading_band
    omega_h = Omega_max sign(q) sat((|q| - q_G) / (q_A - q_G))

with Omega_max = ``BaseParams.omega_max`` [rad/s]. Turning the base by +omega moves the reference's bearing
(and the joint angle it needs) by -omega, so omega_h always drives |q| down; it is zero inside the band (the
paper's base exactly), continuous, odd in q and |omega_h| <= Omega_max. The reference itself turns round the
base at most v_ref / R_min = 0.125 rad/s, under Omega_max = 0.3 rad/s: a base at full turn rate gains on it.

**In the Arkin sum.** The translation behaviours (arm coordination, obstacle avoidance, the anti-deadlock
rule) are untouched: the heading behaviour is the only one acting on omega, bounded on its own. Turning in
place does not move the joint-1 axis when the arm is mounted on the turning axis (``mount_xy`` = 0, the
default), so the dead-zone standstill in translation keeps holding; and it does not move the round footprint,
so the obstacle field's safety argument (``base_host.arbitration``) is unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from base_host.behaviours import MIN_DIST, sat
from common.frames import wrap_angle
from common.params import BaseParams
from common.puma560 import Q_LIMITS, d3

#: [rad] joint 1's symmetric range, from the one arm model
Q1_MAX = float(min(-Q_LIMITS[0][0], Q_LIMITS[0][1]))


def heading_edges(B: BaseParams) -> tuple[float, float]:
    """(q_G, q_A) [rad]: joint-1 angles of the dead band's edge and of the full turn rate (module docstring).

    q_G is kept >= 0 (a margin and band wider than the range shift the ramp out, never invert it).
    """
    q_a = max(Q1_MAX - B.heading_margin, B.heading_band)
    return q_a - B.heading_band, q_a


def joint1_angle(r_xy: np.ndarray, theta: float, mount_yaw: float = 0.0) -> float | None:
    """q1 = wrap(atan2(y, x) - theta - mount_yaw) + asin(d3 / rho) [rad]: joint 1 putting the wrist centre at the
    horizontal offset ``r_xy`` [m] (world axes, from the joint-1 axis) on the forward branch; None when
    rho < MIN_DIST (no direction). Inside rho < d3 (not reachable) asin is taken at 1."""
    x, y = float(r_xy[0]), float(r_xy[1])
    rho = math.hypot(x, y)
    if not rho >= MIN_DIST:
        return None
    return wrap_angle(math.atan2(y, x) - theta - mount_yaw) + math.asin(min(1.0, d3 / rho))


def reference_joint1(r_dgb: np.ndarray, r_gb: np.ndarray | None, theta: float, mount_yaw: float = 0.0) -> float | None:
    """q [rad]: the joint-1 angle the reference needs, unwrapped from the arm's side (module docstring).

    ``r_dgb`` = r_dg - r_b and ``r_gb`` = r_g - r_b [m] (world axes; r_gb None or on the axis: no gripper estimate,
    q is taken the short way from 0); ``theta`` [rad] the base heading. None when r_dgb has no direction.
    """
    q_ref = joint1_angle(r_dgb, theta, mount_yaw)
    if q_ref is None:
        return None
    q_g = joint1_angle(r_gb, theta, mount_yaw) if r_gb is not None else None
    if q_g is None:
        return wrap_angle(q_ref)
    return q_g + wrap_angle(q_ref - q_g)


def heading_rate(q: float | None, B: BaseParams) -> float:
    """Turn rate omega_h [rad/s] of the heading behaviour for the joint-1 angle ``q`` [rad] the reference needs.

    .. math::  \\omega_h = \\Omega_{max}\\, \\mathrm{sign}(q)\\,
               \\mathrm{sat}\\Big(\\frac{|q| - q_G}{q_A - q_G}\\Big)

    0 when |q| <= q_G or q is None or not finite; |omega_h| <= Omega_max always.
    """
    if q is None or not math.isfinite(q):
        return 0.0
    q_g, q_a = heading_edges(B)
    g = sat((abs(q) - q_g) / (q_a - q_g))
    return math.copysign(B.omega_max * g, q) if g > 0.0 else 0.0
