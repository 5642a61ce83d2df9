"""Arbitration of the two behaviours, with the paper's anti-deadlock rule (docs/method.md, "Arbitration").

Pure functions; the only state is the side the base is following an obstacle boundary on,
passed in and handed back (:class:`Arbitration.side`), so the node keeps one integer.

**Sum, bounded** (Arkin-style)::

    v = v_ba + v_bo;   v_b = v  if ||v|| <= V_max,   else V_max v / ||v||

**Anti-deadlock rule.** The sum has unstable stationary points where the arm coordination
pulls the base straight into the obstacle at full speed (v_ba = -v_bo != 0, ||v_ba|| = V_max).
There the command becomes motion along the obstacle boundary: perpendicular to v_bo, norm
V_max, ``v_b = side V_max J n`` with n = v_bo / ||v_bo|| and J the +90 degree rotation
(side +1: counter-clockwise around the obstacle, -1: clockwise). Exact equality never happens
in floating point, so the rule fires inside a tolerance band of width tol = B.deadlock_tol::

    ||v_ba + v_bo|| <= tol   and   ||v_ba|| >= V_max - tol   and   v_bo != 0

**A consistently chosen side.** When the rule first fires the side is chosen once: the side
towards which v_ba already leans (sign of J n . v_ba, the short way round a small obstacle,
the way the plain sum would drift once off the unstable point), or B.boundary_side when the
lean is below B.side_lean_tol (a symmetric set-up). The side is then kept, never re-chosen,
while the rule stays active, so the base cannot dither from one side to the other.

*While the rule stays active* (B.boundary_hold, default True): after the band condition fires,
the base keeps following the boundary for as long as the obstacle still blocks the arm
coordination, i.e. while v_bo != 0 and v_ba . n < 0 (v_ba still has a component into the
obstacle). Why: against a wall the stationary point is *stable* along the wall (the tangential
part of v_ba pulls the base back to the foot of the reference's perpendicular), so a rule that
is active only inside the band pushes the base out of the band, the sum pulls it back in, and the
base dithers in front of the wall for ever. Holding the rule until the way is clear turns it into
boundary following round the wall's end. With boundary_hold False the rule is the paper's, active
inside the band only (the side is still latched over consecutive firings).

**Safety (the paper's consequence).** Within R_L of an obstacle, the command never has a
component towards it, whatever the arm coordination asks. Proof: there v_bo = V_max n with
||n|| = 1, and ||v_ba|| <= V_max. Sum: n . v = n . v_ba + V_max >= V_max - ||v_ba|| >= 0
(Cauchy-Schwarz); bounding multiplies v by lambda = min(1, V_max / ||v||) > 0, so
n . v_b = lambda n . v >= 0. Boundary rule: n . (J n) = 0. Hence n . v_b >= 0 in every case.
For a convex obstacle (a disc, a straight wall) the distance d is convex along any straight
motion, so d(r_b + t v_b) >= d(r_b) + t n . v_b >= d(r_b): even a whole step of the 2 Hz loop
does not bring the base closer.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.params import BaseParams, PaperParams

SUM = "sum"  #: v_ba + v_bo, within V_max
BOUNDED = "bounded"  #: v_ba + v_bo scaled down to V_max
BOUNDARY = "boundary"  #: anti-deadlock rule: along the obstacle boundary

#: [m/s] a v_bo shorter than this has no usable direction and counts as zero (no division by ~0)
MIN_SPEED = 1e-12


class Arbitration(NamedTuple):
    """Result of :func:`arbitrate`: command v_b [m/s] (2,), the rule that fired, the side to pass back in."""

    v_b: np.ndarray
    rule: str
    side: int  #: +1 / -1 while following a boundary (pass it to the next call), 0 otherwise


def bounded_sum(v_ba: np.ndarray, v_bo: np.ndarray, V_max: float) -> tuple[np.ndarray, bool]:
    """v = v_ba + v_bo, scaled to V_max [m/s] when longer; returns (v_b, scaled)."""
    vx, vy = float(v_ba[0]) + float(v_bo[0]), float(v_ba[1]) + float(v_bo[1])
    n = math.hypot(vx, vy)
    if n <= V_max:
        return np.array([vx, vy]), False
    k = V_max / n
    return np.array([k * vx, k * vy]), True


def deadlock(v_ba: np.ndarray, v_bo: np.ndarray, V_max: float, tol: float) -> bool:
    """The paper's condition v_ba = -v_bo != 0, ||v_ba|| = V_max, within the band ``tol`` [m/s]."""
    if math.hypot(float(v_bo[0]), float(v_bo[1])) < MIN_SPEED:
        return False
    sx, sy = float(v_ba[0]) + float(v_bo[0]), float(v_ba[1]) + float(v_bo[1])
    return math.hypot(sx, sy) <= tol and math.hypot(float(v_ba[0]), float(v_ba[1])) >= V_max - tol


def blocked(v_ba: np.ndarray, v_bo: np.ndarray) -> bool:
    """True while the obstacle blocks the arm coordination: v_bo != 0 and v_ba . v_bo < 0."""
    return math.hypot(float(v_bo[0]), float(v_bo[1])) >= MIN_SPEED and float(v_ba[0] * v_bo[0] + v_ba[1] * v_bo[1]) < 0


def choose_side(v_ba: np.ndarray, v_bo: np.ndarray, B: BaseParams) -> int:
    """The side to go round on, chosen once: sign(J n . v_ba), or B.boundary_side if |J n . v_ba| <= B.side_lean_tol.

    J n = (-n_y, n_x) is the counter-clockwise tangent of the obstacle at the base; J n . v_ba [m/s]
    is how fast the arm coordination already pulls the base that way round.
    """
    nb = math.hypot(float(v_bo[0]), float(v_bo[1]))
    lean = (-float(v_bo[1]) * float(v_ba[0]) + float(v_bo[0]) * float(v_ba[1])) / nb
    if abs(lean) <= B.side_lean_tol:
        return B.boundary_side
    return 1 if lean > 0 else -1


def boundary_motion(v_bo: np.ndarray, side: int, V_max: float) -> np.ndarray:
    """Motion along the obstacle boundary [m/s]: side V_max J n, n = v_bo / ||v_bo|| (||v_bo|| >= MIN_SPEED)."""
    k = side * V_max / math.hypot(float(v_bo[0]), float(v_bo[1]))
    return np.array([-k * float(v_bo[1]), k * float(v_bo[0])])


def arbitrate(v_ba: np.ndarray, v_bo: np.ndarray, P: PaperParams, B: BaseParams, side: int = 0) -> Arbitration:
    """Base command v_b [m/s] from v_ba and v_bo [m/s] (module docstring for the rules and the proof).

    ``side`` is the ``Arbitration.side`` of the previous call (0 at start). ||v_b|| <= V_max;
    with v_ba = v_bo = 0 the command is exactly zero.
    """
    following = side != 0
    if following and B.boundary_hold and blocked(v_ba, v_bo):
        return Arbitration(boundary_motion(v_bo, side, P.V_max), BOUNDARY, side)
    if deadlock(v_ba, v_bo, P.V_max, B.deadlock_tol):
        s = side if following else choose_side(v_ba, v_bo, B)
        return Arbitration(boundary_motion(v_bo, s, P.V_max), BOUNDARY, s)
    v_b, scaled = bounded_sum(v_ba, v_bo, P.V_max)
    return Arbitration(v_b, BOUNDED if scaled else SUM, 0)
