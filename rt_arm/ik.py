"""Closed-form inverse kinematics of the Puma 560 (Paul and Zhang 1986), on plain floats.

Frames and lengths are those of :mod:`common.puma560` (shoulder frame, standard DH). The wrist
centre p = (px, py, pz) [m] fixes joints 1 to 3, the orientation fixes joints 4 to 6. Eight
solutions come from three binary choices, each defined here by geometry (checked by forward
round trips, not taken from a table):

- arm: ``RIGHT`` (+1) when the reach in the arm plane :math:`u = p_x c_1 + p_y s_1` is positive,
  ``LEFT`` (-1) when it is negative (the arm turned half a turn and reaching back over the shoulder);
- elbow: ``UP`` (+1) when the elbow lies above the shoulder-to-wrist line, ``DOWN`` (-1) below;
- wrist: the sign of q5.

Arm solution, with :math:`r^2 = p_x^2 + p_y^2`, :math:`L = \\sqrt{a_3^2 + d_4^2}`, :math:`\\phi = atan2(d_4, a_3)`:

.. math::
    u = \\pm\\sqrt{r^2 - d_3^2},\\quad q_1 = atan2(p_y, p_x) + atan2(d_3, u)

    \\cos\\beta = (u^2 + p_z^2 - a_2^2 - L^2) / (2 a_2 L),\\quad q_3 = \\beta - \\phi
    \\quad (\\beta = \\pm\\arccos(\\cdot))

    q_2 = atan2(p_z, u) - atan2(L \\sin\\beta, a_2 + L \\cos\\beta)

with elbow up when :math:`u \\sin\\beta < 0`. Wrist: :math:`R_{36} = R_{03}^T R = R_z(q_4) R_y(-q_5) R_z(q_6)`.

Default configuration (:data:`DEFAULT_CONFIG`, :data:`Q_HOME`): right arm, elbow DOWN. With the
joint-3 limit of +-135 deg the elbow-up right arm only bends 47.7 deg from full stretch, so it
reaches wrist-centre distances of 0.79 m and more in the arm plane: useless for the task's 0.4 to
0.8 m in front of the base at shoulder height. The elbow-down arm covers all of it: over cylindrical
0.4 to 0.8 m (spherical <= 0.8 m), |z| <= 0.31 m and +-60 deg around +x, q2 stays in -96..-3 deg,
q3 in -38..42 deg and q5 (with R_FORWARD) in -98.5..-6 deg: no singularity, no limit. Default gripper
orientation :data:`R_FORWARD`: approach axis (z6) horizontal along +x of the shoulder frame, x6 down;
pointing down would need |q5| > 90 deg with the elbow down, beyond joint 5's 100 deg over most of the
workspace.

Errors (common/errors.py), never NaN: :class:`UnreachableError` (closer than d3 to the joint-1 axis,
beyond full stretch, inside the fold), :class:`SingularError` (the shoulder singularity u = 0, i.e.
cylindrical distance d3, which is where an offset-free Puma would have its wrist centre on the
joint-1 axis; full stretch or full fold, cos(beta) = +-1; q5 = 0 when solving the orientation),
:class:`JointLimitError` (every solution violates a joint limit), :class:`KinematicsError` (non-finite
input).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common import puma560 as P
from common.errors import JointLimitError, KinematicsError, SingularError, UnreachableError

RIGHT, LEFT = 1, -1
UP, DOWN = 1, -1

EPS_SHOULDER = 1e-9  #: [m] |u| below this is the shoulder singularity
EPS_STRETCH = 1e-12  #: [-] |cos(beta)| within this of 1 is full stretch (or full fold)
EPS_WRIST = 1e-9  #: [-] |sin(q5)| below this is the wrist singularity
LIMIT_TOL = 1e-9  #: [rad] a solution this close outside a joint limit is round-off: snapped onto the limit

_A2, _A3, _D3, _D4 = P.a2, P.a3, P.d3, P.d4
_L = P.FOREARM
_PHI = math.atan2(_D4, _A3)
_PI, _TWO_PI = math.pi, 2.0 * math.pi
_LIM = [tuple(row) for row in P.Q_LIMITS.tolist()]
_LIM4, _LIM6 = P.Q_LIMITS[3, 1], P.Q_LIMITS[5, 1]
_LIM5 = P.Q_LIMITS[4, 1]

#: Default gripper orientation in the shoulder frame: z6 (approach) along +x, x6 down, y6 along +y.
R_FORWARD = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
_R_FORWARD_ROWS = R_FORWARD.tolist()


class Config(NamedTuple):
    """Branch labels of a solution: arm (RIGHT/LEFT), elbow (UP/DOWN), wrist (sign of q5)."""

    arm: int
    elbow: int
    wrist: int


def _wrap(a: float) -> float:
    """Angle in (-pi, pi] [rad]."""
    a = math.fmod(a + _PI, _TWO_PI)
    return a + _PI if a <= 0.0 else a - _PI


def _near(a: float, ref: float, lim: float) -> float:
    """The representative a + 2 pi k within [-lim, lim] closest to ref (a itself if none is) [rad]."""
    b = a + _TWO_PI * round((ref - a) / _TWO_PI)
    if b > lim + LIMIT_TOL:
        b -= _TWO_PI
    elif b < -lim - LIMIT_TOL:
        b += _TWO_PI
    return a if abs(b) > lim + LIMIT_TOL else min(max(b, -lim), lim)


def _arm_branches(px: float, py: float, pz: float) -> list[tuple[float, float, float, int, int]]:
    """(q1, q2, q3, arm, elbow) for the four arm branches, no limit check [rad]."""
    if not math.isfinite(px + py + pz):
        raise KinematicsError(f"non-finite wrist-centre target ({px}, {py}, {pz})")
    w = px * px + py * py - _D3 * _D3
    if w < -EPS_SHOULDER:
        raise UnreachableError(f"wrist centre {math.sqrt(px * px + py * py):.6f} m from the joint-1 axis, "
                               f"closer than d3 = {_D3} m")
    u0 = math.sqrt(w) if w > 0.0 else 0.0
    if u0 < EPS_SHOULDER:
        raise SingularError("shoulder singularity: wrist centre at cylindrical distance d3 (u = 0)")
    c = (w + pz * pz - _A2 * _A2 - _L * _L) / (2.0 * _A2 * _L)
    if c > 1.0 + EPS_STRETCH:
        raise UnreachableError(f"wrist centre {math.sqrt(w + _D3 * _D3 + pz * pz):.6f} m from the shoulder, "
                               f"beyond the reach {P.REACH_MAX:.6f} m")
    if c < -1.0 - EPS_STRETCH:
        raise UnreachableError("wrist centre inside the fold (closer to the shoulder than |a2 - L|)")
    if abs(c) > 1.0 - EPS_STRETCH:
        raise SingularError("elbow singularity: full stretch" if c > 0 else "elbow singularity: full fold")
    beta = math.acos(c)
    gamma = math.atan2(_L * math.sin(beta), _L * c + _A2)  # angle at the shoulder, elbow to wrist line
    q3p = beta - _PHI  # sin(beta) > 0; already in (-pi, pi]
    q3m = -beta - _PHI  # sin(beta) < 0
    if q3m <= -_PI:
        q3m += _TWO_PI
    az = math.atan2(py, px)
    out = []
    for arm in (RIGHT, LEFT):
        u = arm * u0
        q1 = _wrap(az + math.atan2(_D3, u))
        elev = math.atan2(pz, u)
        # elbow up <=> u sin(beta) < 0; q2 = elev - atan2(L sin(beta), a2 + L cos(beta))
        up, down = _wrap(elev + arm * gamma), _wrap(elev - arm * gamma)
        if arm == RIGHT:
            out.append((q1, up, q3m, arm, UP))
            out.append((q1, down, q3p, arm, DOWN))
        else:
            out.append((q1, up, q3p, arm, UP))
            out.append((q1, down, q3m, arm, DOWN))
    return out


def _fit(q: float, lo: float, hi: float) -> float | None:
    """q inside [lo, hi], with round-off (LIMIT_TOL) at a limit snapped onto it; None when outside."""
    if lo <= q <= hi:
        return q
    if lo - LIMIT_TOL <= q <= hi + LIMIT_TOL:
        return lo if q < lo else hi
    return None


def _fit_arm(q1: float, q2: float, q3: float) -> tuple[float, float, float] | None:
    (l1, h1), (l2, h2), (l3, h3) = _LIM[0], _LIM[1], _LIM[2]
    if l1 <= q1 <= h1 and l2 <= q2 <= h2 and l3 <= q3 <= h3:
        return q1, q2, q3
    a, b, c = _fit(q1, l1, h1), _fit(q2, l2, h2), _fit(q3, l3, h3)
    return None if a is None or b is None or c is None else (a, b, c)


def _r36(q1: float, q2: float, q3: float, R: list) -> tuple[float, float, float, float, float, float]:
    """Entries m11, m21, m31, m13, m23, m33 of R_36 = R_03^T R."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    (x0, _, z0), (x1, _, z1), (x2, _, z2) = R
    a, b = c1 * x0 + s1 * x1, c1 * z0 + s1 * z1  # horizontal parts along x_1
    return (c23 * a + s23 * x2, c1 * x1 - s1 * x0, c23 * x2 - s23 * a,
            c23 * b + s23 * z2, c1 * z1 - s1 * z0, c23 * z2 - s23 * b)


def _wrist_pair(m11: float, m21: float, m31: float, m13: float, m23: float, m33: float) -> tuple[float, float, float]:
    """The q5 > 0 wrist solution (q4, q5, q6) [rad]; the other is (q4 + pi, -q5, q6 + pi)."""
    q4 = math.atan2(-m23, -m13)
    c4, s4 = math.cos(q4), math.sin(q4)
    s5 = -(c4 * m13 + s4 * m23)
    q5 = math.atan2(s5, m33)
    c5 = math.cos(q5)
    q6 = math.atan2(c4 * m21 - s4 * m11, c5 * (c4 * m11 + s4 * m21) + s5 * m31)
    return q4, q5, q6


def _target(T) -> tuple[float, float, float, list]:
    rows = T.tolist() if isinstance(T, np.ndarray) else T
    if len(rows) < 3 or any(len(r) < 4 for r in rows[:3]):
        raise KinematicsError("target pose must be a 4x4 (or 3x4) homogeneous transform")
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = rows[:3]
    R = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]
    if not math.isfinite(r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22):
        raise KinematicsError("non-finite target orientation")
    return px, py, pz, R


def _branches(T, within_limits: bool) -> list[tuple[float, float, float, float, float, float, int, int, int]]:
    """Every solution of T as (q1..q6, arm, elbow, wrist); joint limits applied when within_limits."""
    px, py, pz, R = _target(T)
    out = []
    lo5, hi5 = _LIM[4]
    for q1, q2, q3, arm, elbow in _arm_branches(px, py, pz):
        if within_limits:
            fitted = _fit_arm(q1, q2, q3)
            if fitted is None:
                continue
            q1, q2, q3 = fitted
        m = _r36(q1, q2, q3, R)
        if math.hypot(m[3], m[4]) < EPS_WRIST:  # on any arm branch inside the limits: no silent branch jump
            raise SingularError("wrist singularity: q5 = 0 (joint 4 and 6 axes aligned)")
        q4, q5, q6 = _wrist_pair(*m)
        if within_limits:
            q5 = _fit(q5, lo5, hi5)
            if q5 is None:
                continue
        out.append((q1, q2, q3, q4, q5, q6, arm, elbow, 1))
        out.append((q1, q2, q3, q4 - _PI if q4 > 0.0 else q4 + _PI, -q5, q6 - _PI if q6 > 0.0 else q6 + _PI,
                    arm, elbow, -1))
    return out


def solutions(T, within_limits: bool = True) -> np.ndarray:
    """Every solution q [rad] of the frame-6 pose T (4x4, shoulder frame, [m]) as a (k, 6) array.

    Up to 8 rows, angles in (-pi, pi], each reproducing T by :func:`common.puma560.forward` to
    round-off. With ``within_limits`` (default) only solutions inside :data:`~common.puma560.Q_LIMITS`.

    Raises UnreachableError, SingularError (shoulder, stretch, q5 = 0), JointLimitError (no
    solution inside the limits), KinematicsError (non-finite T).
    """
    sols = _branches(T, within_limits)
    if not sols:
        raise JointLimitError("every inverse-kinematics solution violates a joint limit")
    return np.array([s[:6] for s in sols])


def branches(T, within_limits: bool = True) -> list[tuple[np.ndarray, Config]]:
    """:func:`solutions` with the branch labels of each solution."""
    return [(np.array(s[:6]), Config(*s[6:])) for s in _branches(T, within_limits)]


def configuration(q) -> Config:
    """Branch labels of the joint vector q [rad] (the inverse of the branch choice in :func:`solutions`)."""
    q1, q2, q3, _, q5, _ = q.tolist() if isinstance(q, np.ndarray) else q
    c2 = math.cos(q2)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    u = _A2 * c2 + _A3 * c23 - _D4 * s23
    return Config(RIGHT if u >= 0.0 else LEFT, UP if u * math.sin(q3 + _PHI) < 0.0 else DOWN, 1 if q5 >= 0.0 else -1)


def _ref(q_ref) -> list[float]:
    r = q_ref.tolist() if isinstance(q_ref, np.ndarray) else list(q_ref)
    if len(r) != 6 or not math.isfinite(sum(r)):
        raise KinematicsError(f"q_ref must be 6 finite joint angles, got {q_ref!r}")
    return r


def _closest(cands, ref: list[float]) -> list[float]:
    """The candidate (q1..q6, ...) nearest ref after shifting q4 and q6 by 2 pi within limits."""
    best, best_d = None, math.inf
    r1, r2, r3, r4, r5, r6 = ref
    for c in cands:
        q4, q6 = c[3], c[5]  # in (-pi, pi]: shift only when more than half a turn from the reference
        if not -_PI <= q4 - r4 <= _PI:
            q4 = _near(q4, r4, _LIM4)
        if not -_PI <= q6 - r6 <= _PI:
            q6 = _near(q6, r6, _LIM6)
        d = ((c[0] - r1) ** 2 + (c[1] - r2) ** 2 + (c[2] - r3) ** 2
             + (q4 - r4) ** 2 + (c[4] - r5) ** 2 + (q6 - r6) ** 2)
        if d < best_d:
            best, best_d = [c[0], c[1], c[2], q4, c[4], q6], d
    return best


def nearest(T, q_ref) -> np.ndarray:
    r"""The solution of T (4x4 [m]) inside the joint limits closest to q_ref (6 [rad]).

    Distance :math:`\sum_j (q_j - q_{ref,j})^2` after moving q4 and q6 by multiples of 2 pi (within
    their +-266 deg) towards q_ref; joints 1, 2, 3 and 5 have ranges under 2 pi, so each angle has one
    representative. Following a smooth path with the previous answer as q_ref stays on one branch.

    Raises as :func:`solutions` (JointLimitError when no solution is inside the limits).
    """
    ref = _ref(q_ref)
    cands = _branches(T, True)
    if not cands:
        raise JointLimitError("every inverse-kinematics solution violates a joint limit")
    return np.array(_closest(cands, ref))


def arm_angles(p, q_ref) -> tuple[float, float, float]:
    """Joints 1 to 3 [rad] placing the wrist centre at p (3, shoulder frame [m]), nearest q_ref[:3].

    Raises UnreachableError, SingularError (shoulder, stretch), JointLimitError, KinematicsError.
    """
    px, py, pz = p.tolist() if isinstance(p, np.ndarray) else p
    r1, r2, r3 = (q_ref.tolist() if isinstance(q_ref, np.ndarray) else q_ref)[:3]
    best, best_d = None, math.inf
    for b in _arm_branches(px, py, pz):
        fitted = _fit_arm(b[0], b[1], b[2])
        if fitted is not None:
            q1, q2, q3 = fitted
            d = (q1 - r1) ** 2 + (q2 - r2) ** 2 + (q3 - r3) ** 2
            if d < best_d:
                best, best_d = fitted, d
    if best is None:
        if not math.isfinite(r1 + r2 + r3):
            raise KinematicsError(f"q_ref must be finite, got {q_ref!r}")
        raise JointLimitError(f"every arm solution for the wrist centre {p} violates a joint limit")
    return best


def wrist_angles(q1: float, q2: float, q3: float, R, q_ref) -> tuple[float, float, float]:
    """Joints 4 to 6 [rad] giving frame 6 the orientation R (3x3, shoulder frame) when possible.

    Of the two wrist solutions the one nearest q_ref[3:6] (q4, q6 shifted by 2 pi within limits).
    When q5 would leave its limits it is clamped to the limit, keeping q4 and q6: the approach axis
    then points as near R's as joint 5 allows, and the answer stays continuous. At the wrist
    singularity (|sin q5| < EPS_WRIST) q4 stays at q_ref[3] and q6 takes up the rest of the roll.
    Never raises on a finite R: the wrist centre does not depend on joints 4 to 6.
    """
    rows = _R_FORWARD_ROWS if R is R_FORWARD else R.tolist() if isinstance(R, np.ndarray) else R
    ref = q_ref.tolist() if isinstance(q_ref, np.ndarray) else q_ref
    r4, r5, r6 = ref[3], ref[4], ref[5]
    m11, m21, m31, m13, m23, m33 = _r36(q1, q2, q3, rows)
    if not math.isfinite(m11 + m21 + m31 + m13 + m23 + m33):
        raise KinematicsError("non-finite gripper orientation")
    if math.hypot(m13, m23) < EPS_WRIST:
        q4 = min(max(r4, -_LIM4), _LIM4)
        if m33 > 0.0:
            return q4, 0.0, _near(math.atan2(m21, m11) - q4, r6, _LIM6)
        return q4, math.copysign(_LIM5, r5), min(max(r6, -_LIM6), _LIM6)
    q4, q5, q6 = _wrist_pair(m11, m21, m31, m13, m23, m33)
    q5c = min(q5, _LIM5)
    a = (_near(q4, r4, _LIM4), q5c, _near(q6, r6, _LIM6))
    b = (_near(q4 + _PI, r4, _LIM4), -q5c, _near(q6 + _PI, r6, _LIM6))
    da = (a[0] - r4) ** 2 + (a[1] - r5) ** 2 + (a[2] - r6) ** 2
    db = (b[0] - r4) ** 2 + (b[1] - r5) ** 2 + (b[2] - r6) ** 2
    return a if da <= db else b


def nearest_position(p, q_ref, R=None) -> np.ndarray:
    """Joint vector [rad] putting the wrist centre exactly at p (3, shoulder frame [m]).

    Joints 1 to 3 from :func:`arm_angles` (nearest q_ref), joints 4 to 6 from :func:`wrist_angles`
    with orientation R (default :data:`R_FORWARD`), met when joint 5's limit allows. This is what the
    paper controls: the wrist-centre (gripper) position.

    Raises UnreachableError, SingularError (shoulder, stretch), JointLimitError, KinematicsError.
    """
    ref = _ref(q_ref)
    q1, q2, q3 = arm_angles(p, ref)
    q4, q5, q6 = wrist_angles(q1, q2, q3, R_FORWARD if R is None else R, ref)
    return np.array([q1, q2, q3, q4, q5, q6])


def clamp_to_workspace(p, margin: float = 1e-3) -> np.ndarray:
    r"""The point of the reachable wrist-centre workspace nearest p (3 [m]), shrunk by margin [m].

    Workspace (joint limits aside): cylindrical distance :math:`\ge d_3 + margin` and spherical
    distance from the shoulder :math:`\le R_{reach} - margin`; a point already inside is returned
    unchanged. A margin of 1 mm also keeps clear of the fold near the shoulder.
    """
    x, y, z = (float(c) for c in p)
    if not math.isfinite(x + y + z):
        raise KinematicsError(f"non-finite wrist-centre target {p!r}")
    if not 0.0 < margin < 0.1:
        raise KinematicsError(f"clamp margin must be in (0, 0.1) m, got {margin}")
    r_min, s_max = _D3 + margin, P.REACH_MAX - margin
    z_rim = math.sqrt(s_max * s_max - r_min * r_min)
    r = math.hypot(x, y)
    ux, uy = (x / r, y / r) if r > 1e-12 else (1.0, 0.0)
    s = math.sqrt(r * r + z * z)
    if s > s_max:  # project onto the sphere, then onto the rim if that falls inside the cylinder
        x, y, z, r = x * s_max / s, y * s_max / s, z * s_max / s, r * s_max / s
    if r < r_min:
        x, y, r = ux * r_min, uy * r_min, r_min
        if abs(z) > z_rim:
            z = math.copysign(z_rim, z)
    return np.array([x, y, z])


def _home() -> np.ndarray:
    """Q_HOME: wrist centre 0.6 m in front of the shoulder at shoulder height, right arm, elbow down."""
    T = np.eye(4)
    T[:3, :3] = R_FORWARD
    T[:3, 3] = (0.6, 0.0, 0.0)
    for q, cfg in branches(T):
        if cfg.arm == RIGHT and cfg.elbow == DOWN and abs(q[3]) < 1.0:
            return q
    raise AssertionError("no default-configuration home pose")  # pragma: no cover


DEFAULT_CONFIG = Config(RIGHT, DOWN, -1)  #: right arm, elbow down, q5 < 0 (with R_FORWARD: q4, q6 near 0)
Q_HOME = _home()  #: [rad] a start pose in DEFAULT_CONFIG; use it as the first q_ref
