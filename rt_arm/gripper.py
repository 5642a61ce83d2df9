"""Gripper control: coordination factor, virtual vehicle, gripper update, frames (docs/method.md, "Gripper control").

Pure functions, no I/O and no clock: the node (``rt_arm.node``) hands them the latest odometry,
the path and ``dt``. Names are the paper's.

Frames (world, base, the shoulder frame on its mount): :mod:`common.frames`.

The arm is position-controlled: the node keeps the commanded gripper r_gb (= the commanded wrist
centre) in the shoulder frame, so a new odometry sample changes what the arm *believes*, not what it
physically holds. The gripper law is linear and rotation-invariant, so running it in the shoulder frame
is the paper's law whenever theta is constant (the paper commands translation only).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.errors import KinematicsError, UnreachableError
from common.params import PaperParams
from common.paths import Path
from common.puma560 import wrist_centre
from rt_arm import ik

#: [m per unit s] below this ||p'(s)|| the virtual vehicle treats the path as stationary (no division by ~0)
MIN_PATH_SPEED = 1e-9


# ---------------------------------------------------------------- the paper's laws

def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def coordination_factor(r_dgb: np.ndarray, P: PaperParams) -> float:
    """Coordination factor C [-] (docs/method.md, Figure 4).

    .. math::  C = 1 \\text{ if } d_{cyl} > R_{min} \\text{ and } d_{sph} < R_{max}, \\text{ else } 0

    with d_sph = ||r_dgb|| [m] and d_cyl = ||r~_dgb|| [m] (its xy projection). With ``P.C_ramp`` = w > 0
    [m], C instead rises smoothly (smoothstep) from 0 at the bound to 1 at w inside it:
    C = S((d_cyl - R_min) / w) S((R_max - d_sph) / w); it is still exactly 0 outside (R_min, R_max).
    """
    x, y, z = float(r_dgb[0]), float(r_dgb[1]), float(r_dgb[2])
    d_cyl = math.sqrt(x * x + y * y)
    d_sph = math.sqrt(x * x + y * y + z * z)
    if not (d_cyl > P.R_min and d_sph < P.R_max):
        return 0.0
    w = P.C_ramp
    if w <= 0.0:
        return 1.0
    return _smoothstep((d_cyl - P.R_min) / w) * _smoothstep((P.R_max - d_sph) / w)


def virtual_vehicle(s: float, C: float, e_norm: float, path: Path, P: PaperParams, dt: float) -> float:
    """One explicit-Euler step of the virtual vehicle; returns s[k+1] in [0, 1].

    .. math::  \\dot s = C \\, v_{ref} \\, e^{-\\alpha \\|r_{g,err}\\|} / \\|p'(s)\\|

    ``s`` [-], ``C`` [-], ``e_norm`` = ||r_g,err|| [m], ``dt`` [s] (the Cartesian period, 1/65 s).
    The reference point p(s) then moves at most v_ref [m/s] along the path, slows down when the
    gripper lags (alpha [1/m]) and stands still when C = 0.

    Defaults (``PaperParams``): v_ref = 0.05 m/s, a quarter of the base's V_max = 0.2 m/s, so a base at
    full speed always gains on the reference; alpha = 10 /m halves the reference speed at ~7 cm of
    error. The steady lag of the gripper law at v_ref is v_ref T / gamma ~ 1.5 cm (Theorem 4.5),
    where exp(-alpha e) ~ 0.87 already slows the reference to ~1.35 cm of lag.
    """
    if C <= 0.0:
        return min(max(s, 0.0), 1.0)
    speed = max(path.speed(s), MIN_PATH_SPEED)
    s_next = s + dt * C * P.v_ref * math.exp(-P.alpha * e_norm) / speed
    return min(max(s_next, 0.0), 1.0)


def gripper_update(r_gb: np.ndarray, r_dgb: np.ndarray, gamma: float,
                   step: np.ndarray | None = None) -> np.ndarray:
    """The discrete proportional gripper law (65 Hz, position-controlled arm); returns r_gb[k+1] [m].

    .. math::  r_{gb}[k+1] = r_{gb}[k] + \\gamma \\, (r_{dgb}[k] - r_{gb}[k]), \\quad \\gamma \\in (0, 1)

    Both vectors [m] in the same frame (the node uses the shoulder frame). The world-frame error
    then obeys e[k+1] = (1 - gamma) e[k] + (r_dg[k+1] - r_dg[k]) (Theorem 4.5, discrete form): at a constant
    reference speed v it settles at the lag v T / gamma behind the reference (15.4 mm at v_ref = 0.05 m/s,
    T = 1/65 s, gamma = 0.05).

    Reference feed-forward (``step`` = the reference's own next step r_dg[k+1] - r_dg[k] [m], world axes;
    ``ArmParams.feedforward``; None: the paper's law above, bit for bit):

    .. math::  r_{gb}[k+1] = r_{gb}[k] + \\gamma \\, (r_{dgb}[k] - r_{gb}[k]) + (r_{dg}[k+1] - r_{dg}[k])

    Corollary of Theorem 4.5: e[k+1] = (1 - gamma) e[k] + d[k], with d[k] the feed-forward's miss (the true
    reference step less ``step``), so ||e[k]|| <= (1 - gamma)^k ||e[0]|| + (1 - (1 - gamma)^k) delta / gamma
    for ||d|| <= delta (:func:`tracking_bound` with step = delta). An exact feed-forward (delta = 0: the
    virtual vehicle gives s[k+1] before the command is formed) leaves the pure exponential
    ||e[k]|| = (1 - gamma)^k ||e[0]||: gamma's convergence of the residual is kept and the steady-state lag
    v T / gamma vanishes.
    """
    r_next = r_gb + gamma * (np.asarray(r_dgb, dtype=float) - r_gb)
    if step is None:
        return r_next
    return r_next + np.asarray(step, dtype=float)


def tracking_bound(e0: float, k: int, gamma: float, step: float) -> float:
    """Theorem 4.5, discrete form: ||e[k]|| <= (1-gamma)^k ||e[0]|| + (1 - (1-gamma)^k) step / gamma [m].

    ``step`` [m] bounds the reference motion per Cartesian step (v T) for the paper's law, or the miss of
    the feed-forward for the law with reference feed-forward (:func:`gripper_update`); ``e0`` [m] the
    initial error.
    """
    a = (1.0 - gamma) ** k
    return a * e0 + (1.0 - a) * step / gamma


# ---------------------------------------------------------------- commanded wrist centre -> joint set-points

OK, CLAMPED, FAILED, JUMP = "ok", "clamped", "failed", "jump"


class SetPoint(NamedTuple):
    """Result of :func:`joint_setpoints`: q [rad] (6 finite floats), the wrist centre p [m] it reaches
    (shoulder frame), and ``status``: OK, CLAMPED (p moved into the workspace), FAILED or JUMP
    (the previous set-point is kept)."""

    q: list[float]
    p: np.ndarray
    status: str


def joint_setpoints(p: np.ndarray, q_prev: list[float], max_step: float, margin: float = 0.005) -> SetPoint:
    """Joint set-points [rad] for the commanded wrist centre ``p`` [m] (shoulder frame), continuous from ``q_prev``.

    Position-only IK with the fixed gripper orientation of :func:`rt_arm.ik.nearest_position` (the solution
    nearest q_prev). An unreachable p is first clamped to the reachable workspace shrunk by ``margin`` [m]
    (:func:`rt_arm.ik.clamp_to_workspace`) and solved again. Never NaN: when no solution exists (joint
    limits, singularity), or when the answer is more than ``max_step`` [rad] from q_prev on some joint
    (a branch switch), q_prev is kept and p is the wrist centre of q_prev.
    """
    status = OK
    try:
        try:
            q = ik.nearest_position(p, q_prev)
        except UnreachableError:
            p = ik.clamp_to_workspace(p, margin)
            status = CLAMPED
            q = ik.nearest_position(p, q_prev)
    except KinematicsError:
        return SetPoint(list(q_prev), wrist_centre(q_prev), FAILED)
    ql = q.tolist()
    if not math.isfinite(sum(ql)):  # pragma: no cover - ik raises rather than return NaN
        return SetPoint(list(q_prev), wrist_centre(q_prev), FAILED)
    if max(abs(a - b) for a, b in zip(ql, q_prev)) > max_step:
        return SetPoint(list(q_prev), wrist_centre(q_prev), JUMP)
    return SetPoint(ql, np.asarray(p, dtype=float), status)
