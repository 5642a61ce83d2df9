"""Landmarks in a laser scan: segmentation, circle and line fits, matching to the scenario's map.

Pure functions, base frame (angle 0 along the base's x axis, counter-clockwise positive, origin at the base
centre, where the laser is). The map is the scenario's obstacles (``common.obstacles``): a circle is a point
landmark (its centre), a wall a line landmark (the face the base sees).

1. Points: the returns with ``range_min <= r < range_max``, p_i = r_i (cos a_i, sin a_i).
2. Segments: consecutive returns (ray order, wrapping round a full turn) closer than ``gap`` [m]; a range jump
   (an obstacle in front of another) starts a new segment, so a partly hidden landmark keeps its own arc.
3. Circle of known radius R: the centre c minimises sum_i (|p_i - c| - R)^2, solved by Gauss-Newton from the
   arc's mid point pushed back by R (robust for short arcs). Jacobian rows J_i = -(p_i - c)^T / |p_i - c|;
   cov(c) = sigma^2 (J^T J)^-1 with sigma^2 the residual variance (floored at the range noise). J^T J is 2x2:
   its sums and inverse are taken in scalars (numpy's 2x2 determinant, solve and inverse were most of the fit's
   cost; docs/reliability.md, finding 15).
4. Line: total least squares. With the centroid m and the scatter matrix S = sum (p_i - m)(p_i - m)^T the
   normal n is the eigenvector of the least eigenvalue; rho = n . m >= 0 (n turned to point away from the
   laser), alpha = atan2(n_y, n_x). Residuals d_i = n . p_i - rho; var(rho) = sigma^2 / k,
   var(alpha) = sigma^2 / lambda_max (lambda_max: the scatter along the line).
5. Matching: a segment is tried against every landmark the map predicts in view (against a wall with only its
   points beside the wall's straight part, as the predicted pose puts them: a cap is round, not the line); it is
   taken for the one of least Mahalanobis distance d^2 = nu^T S^-1 nu (nu: innovation, S: its covariance from
   the filter) below ``gate`` (chi-square), with a fit residual below ``rms_max``; each landmark is matched once
   per scan. The circle fit depends on the segment and the radius alone, so a segment is fitted once per radius
   among the circles in range, not once per circle (three circles of one radius: one fit, not three). A
   segment of another shape (a wall's points against a circle, two landmarks run together) fails the residual
   test: an outlier is dropped, never fused. With ``assoc`` the gate is left to the caller
   (``base_host.localisation``, "Consistency"): a fit near its landmark's prediction is its measurement, and the
   caller tests it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.messages import Scan
from common.obstacles import CircleObstacle, Obstacle, WallObstacle

TWO_PI = 2.0 * math.pi
TRIM_ROUNDS = 4  #: [-] refits at most, each without the points beyond 3 robust standard deviations


class CircleFit(NamedTuple):
    """A fitted circle of known radius: centre (x, y) [m] base frame, its covariance [m^2], residual RMS [m]."""

    centre: np.ndarray
    cov: np.ndarray
    rms: float
    n: int


class LineFit(NamedTuple):
    """A fitted line n . p = rho, n = (cos alpha, sin alpha) pointing away from the laser; rho [m] >= 0,
    alpha [rad]; cov of (rho, alpha); residual RMS [m]; the extent (t0, t1) [m] of the points along the line
    (t measured along (-sin alpha, cos alpha) from the foot of the normal)."""

    rho: float
    alpha: float
    cov: np.ndarray
    rms: float
    n: int
    extent: tuple[float, float]


class WallFace(NamedTuple):
    """A wall's axis in the world: unit normal angle phi [rad], offset d [m] (n . q = d on the axis), half
    thickness h [m], end points a, b."""

    phi: float
    d: float
    h: float
    a: np.ndarray
    b: np.ndarray


class Map(NamedTuple):
    """The landmarks of a scenario: circles (m, 3) rows (cx, cy, R) [m]; walls; and the index in the scenario's
    obstacles of each circle and each wall (``circle_ids``, ``wall_ids``: what ``PoseEst.matched`` names)."""

    circles: np.ndarray
    walls: tuple[WallFace, ...]
    circle_ids: tuple[int, ...] = ()
    wall_ids: tuple[int, ...] = ()

    @property
    def empty(self) -> bool:
        return self.circles.shape[0] == 0 and not self.walls

    def obstacle(self, kind: str, index: int) -> int:
        """The scenario obstacle index of landmark ``index`` of ``kind`` ("circle" | "wall")."""
        return (self.circle_ids if kind == "circle" else self.wall_ids)[index]


def landmark_map(obstacles: tuple[Obstacle, ...]) -> Map:
    """The landmark map of a scenario's obstacles (circles by centre and radius, walls by their axis)."""
    circles, circle_ids, walls, wall_ids = [], [], [], []
    for i, o in enumerate(obstacles):
        if isinstance(o, CircleObstacle):
            circles.append((o.centre[0], o.centre[1], o.radius))
            circle_ids.append(i)
        elif isinstance(o, WallObstacle):
            a, b = np.asarray(o.a, dtype=float), np.asarray(o.b, dtype=float)
            e = (b - a) / np.linalg.norm(b - a)
            n = np.array([-e[1], e[0]])
            walls.append(WallFace(math.atan2(n[1], n[0]), float(n @ a), 0.5 * o.thickness, a, b))
            wall_ids.append(i)
    return Map(np.array(circles, dtype=float).reshape(-1, 3), tuple(walls), tuple(circle_ids), tuple(wall_ids))


def scan_points(scan: Scan, range_min: float) -> np.ndarray:
    """(k, 2) base-frame points [m] of the returns of a well-formed scan, in ray order."""
    r = np.asarray(scan.ranges, dtype=float)
    i = np.flatnonzero((r >= range_min) & (r < float(scan.range_max)))
    a = float(scan.angle_min) + float(scan.angle_step) * i
    return np.column_stack((r[i] * np.cos(a), r[i] * np.sin(a)))


def segments(points: np.ndarray, gap: float, min_points: int, full_turn: bool = True) -> list[np.ndarray]:
    """Index arrays of the segments of ``points`` (ray order): neighbours closer than ``gap`` [m] belong
    together; with ``full_turn`` the last and first segments merge across the wrap. Segments of fewer than
    ``min_points`` are dropped."""
    k = points.shape[0]
    if k == 0:
        return []
    breaks = np.flatnonzero(np.hypot(*np.diff(points, axis=0).T) > gap) + 1
    parts = np.split(np.arange(k), breaks)
    if full_turn and len(parts) > 1 and math.hypot(*(points[-1] - points[0])) <= gap:
        parts = [np.concatenate((parts[-1], parts[0]))] + parts[1:-1]
    return [p for p in parts if p.size >= min_points]


def _median(a: np.ndarray) -> float:
    """``np.median`` of a finite 1-d array, without its generic machinery: the middle element, or the mean of the
    two middle ones (the same value)."""
    h = a.size // 2
    if a.size % 2:
        return float(np.partition(a, h)[h])
    q = np.partition(a, (h - 1, h))
    return float((q[h - 1] + q[h]) / 2)


def _inliers(res: np.ndarray, sigma_min: float) -> np.ndarray:
    """Points whose residual is within 3 robust standard deviations (1.4826 MAD, floored at ``sigma_min``)."""
    s = max(1.4826 * _median(np.abs(res - _median(res))), sigma_min)
    return np.abs(res) <= 3.0 * s


def fit_circle(p: np.ndarray, radius: float, sigma_min: float) -> CircleFit | None:
    """Centre of the circle of ``radius`` [m] through the points ``p`` (k, 2) [m] (module docstring, 3), refitted
    without the points beyond 3 robust standard deviations until they settle (outliers: stray returns, a foreign object
    touching the arc); None for fewer than 3 points or a degenerate fit. ``sigma_min`` [m]: floor of the
    residual std."""
    fit = _fit_circle(p, radius, sigma_min)
    keep = np.ones(p.shape[0], dtype=bool)
    for _ in range(TRIM_ROUNDS):
        if fit is None:
            return None
        k2 = _inliers(np.hypot(*(p - fit.centre).T) - radius, sigma_min)
        if np.array_equal(k2, keep) or k2.sum() < 3:
            break
        keep = k2
        fit = _fit_circle(p[keep], radius, sigma_min)
    return fit


def _fit_circle(p: np.ndarray, radius: float, sigma_min: float, iters: int = 8) -> CircleFit | None:
    """Gauss-Newton on sum_i (|p_i - c| - R)^2 (module docstring, 3) with the 2x2 normal equations in scalars:
    u_i = (p_i - c) / |p_i - c| (J_i = -u_i^T), J^T J = [[a, b], [b, d]] = sum_i u_i u_i^T, -J^T res = sum_i u_i res_i,
    step = (J^T J)^-1 (-J^T res) by Cramer's rule; cov(c) = s^2 (J^T J)^-1."""
    k = p.shape[0]
    if k < 3:
        return None
    x, y = p[:, 0].copy(), p[:, 1].copy()  # contiguous: each vector operation below is one pass
    mx, my = float(x.mean()), float(y.mean())
    # start: the arc's mid point pushed away from the laser by R (robust for short arcs)
    nm = max(math.hypot(mx, my), 1e-9)
    cx, cy = mx + radius * mx / nm, my + radius * my / nm
    for _ in range(iters):
        dx, dy = x - cx, y - cy
        rr = np.hypot(dx, dy)
        if float(rr.min()) < 1e-9:
            return None
        ux, uy = dx / rr, dy / rr
        res = rr - radius
        a, b, d = float(ux @ ux), float(ux @ uy), float(uy @ uy)
        det = a * d - b * b
        if det <= 1e-9 * (a + d) ** 2:
            return None  # all points on one line through c: the centre is not determined
        gx, gy = float(ux @ res), float(uy @ res)
        sx, sy = (d * gx - b * gy) / det, (a * gy - b * gx) / det
        cx, cy = cx + sx, cy + sy
        if math.hypot(sx, sy) < 1e-7:
            break
    dx, dy = x - cx, y - cy
    rr = np.hypot(dx, dy)
    res = rr - radius
    rs = np.maximum(rr, 1e-9)
    ux, uy = dx / rs, dy / rs
    a, b, d = float(ux @ ux), float(ux @ uy), float(uy @ uy)
    det = a * d - b * b
    ss = float(res @ res)
    rms = math.sqrt(ss / k)
    s2 = max(ss / max(k - 2, 1), sigma_min**2)
    if det == 0.0:
        return None
    c = np.array([cx, cy])
    cov = (s2 / det) * np.array([[d, -b], [-b, a]])
    if not (math.isfinite(cx) and math.isfinite(cy) and np.all(np.isfinite(cov))):
        return None
    return CircleFit(c, cov, rms, k)


def fit_line(p: np.ndarray, sigma_min: float) -> LineFit | None:
    """Total-least-squares line through ``p`` (k, 2) [m] (module docstring, 4), refitted without the points
    beyond 3 robust standard deviations until they settle; None below 3 points."""
    fit = _fit_line(p, sigma_min)
    keep = np.ones(p.shape[0], dtype=bool)
    for _ in range(TRIM_ROUNDS):
        if fit is None:
            return None
        k2 = _inliers(p @ np.array([math.cos(fit.alpha), math.sin(fit.alpha)]) - fit.rho, sigma_min)
        if np.array_equal(k2, keep) or k2.sum() < 3:
            break
        keep = k2
        fit = _fit_line(p[keep], sigma_min)
    return fit


def _fit_line(p: np.ndarray, sigma_min: float) -> LineFit | None:
    k = p.shape[0]
    if k < 3:
        return None
    m = p.mean(axis=0)
    q = p - m
    w, v = np.linalg.eigh(q.T @ q)  # ascending
    n = v[:, 0]
    rho = float(n @ m)
    if rho < 0:
        n, rho = -n, -rho
    res = p @ n - rho
    rms = float(np.sqrt(np.mean(res**2)))
    s2 = max(float(res @ res) / max(k - 2, 1), sigma_min**2)
    lam = max(float(w[1]), 1e-12)
    cov = np.diag([s2 / k, s2 / lam])
    t = p @ np.array([-n[1], n[0]])
    return LineFit(rho, math.atan2(n[1], n[0]), cov, rms, k, (float(t.min()), float(t.max())))


def wrap(a: float) -> float:
    """Angle ``a`` [rad] wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def predict_circle(pose: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h(x) = R(-theta) (c - p) [m] and its Jacobian H (2, 3) w.r.t. (x, y, theta)."""
    x, y, th = pose
    cs, sn = math.cos(th), math.sin(th)
    dx, dy = c[0] - x, c[1] - y
    h = np.array([cs * dx + sn * dy, -sn * dx + cs * dy])
    H = np.array([[-cs, -sn, -sn * dx + cs * dy],
                  [sn, -cs, -cs * dx - sn * dy]])
    return h, H


CAP_MARGIN = 0.02  #: [m] points within this of a wall's axis ends (from the predicted pose) count as its caps


def on_face(p: np.ndarray, pose: np.ndarray, w: WallFace) -> np.ndarray:
    """Which base-frame points ``p`` (k, 2), put in the world through the predicted ``pose``, lie beside the straight
    part of wall ``w`` (projected on its axis at least CAP_MARGIN [m] inside its ends), not on its round caps."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    qx, qy = x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]
    e = w.b - w.a
    L = float(np.hypot(*e))
    t = ((qx - w.a[0]) * e[0] + (qy - w.a[1]) * e[1]) / L
    return (t >= CAP_MARGIN) & (t <= L - CAP_MARGIN)


def predict_wall(pose: np.ndarray, w: WallFace) -> tuple[np.ndarray, np.ndarray, float]:
    """h(x) = (rho, alpha) of the face of wall ``w`` the base sees and H (2, 3); also sign (+-1) of the normal
    used. With n = (cos phi, sin phi) turned so that the base lies behind it, d_n = n . a:
    rho = d_n - h - n . p, alpha = phi_n - theta."""
    x, y, th = pose
    sgn = 1.0 if w.d - (math.cos(w.phi) * x + math.sin(w.phi) * y) >= 0 else -1.0
    phi = w.phi if sgn > 0 else w.phi + math.pi
    nx, ny = math.cos(phi), math.sin(phi)
    rho = sgn * w.d - w.h - (nx * x + ny * y)
    h = np.array([rho, wrap(phi - th)])
    H = np.array([[-nx, -ny, 0.0], [0.0, 0.0, -1.0]])
    return h, H, sgn


class Match(NamedTuple):
    """A measurement matched to a landmark: kind ("circle" | "wall"), landmark index, z, h(x), H, R, d^2."""

    kind: str
    index: int
    z: np.ndarray
    h: np.ndarray
    H: np.ndarray
    R: np.ndarray
    d2: float


def _innovation(z: np.ndarray, h: np.ndarray, kind: str) -> np.ndarray:
    nu = z - h
    if kind == "wall":
        nu[1] = wrap(float(nu[1]))
    return nu


def _associated(nu: np.ndarray, kind: str, d2: float, gate: float, assoc: tuple[float, float] | None) -> bool:
    if assoc is None:
        return d2 <= gate
    if kind == "circle":
        return math.hypot(float(nu[0]), float(nu[1])) <= assoc[0]
    return abs(float(nu[0])) <= assoc[0] and abs(float(nu[1])) <= assoc[1]


def match_scan(points: np.ndarray, segs: list[np.ndarray], pose: np.ndarray, P: np.ndarray, lmap: Map,
               sigma: float, gate: float, rms_max: float, range_max: float,
               min_wall_len: float = 0.2, assoc: tuple[float, float] | None = None) -> list[Match]:
    """The landmarks seen in a scan's segments from the predicted ``pose`` (x, y, theta) with covariance ``P``
    (3x3, the pose block) (module docstring, 5). ``sigma`` [m]: range noise; ``gate``: chi-square bound on
    d^2 (2 degrees of freedom); ``rms_max`` [m]: largest fit residual RMS.

    ``assoc`` = (metres, radians): associate by distance instead: a fit whose innovation is within it (a circle's
    centre within ``assoc[0]`` of its prediction; a wall's rho and alpha within both) is the landmark's
    measurement whatever its d^2 (the least d^2 still wins), for the caller to test for consistency."""
    taken: set[tuple[str, int]] = set()
    out: list[Match] = []
    cands = []
    in_range = []  # (index, R, h, H, H P H^T) of each circle within range: its prediction, once per scan
    for j, (cx, cy, R) in enumerate(lmap.circles):
        h, H = predict_circle(pose, np.array([cx, cy]))
        if float(np.hypot(*h)) <= range_max:
            in_range.append((j, float(R), h, H, H @ P @ H.T))
    for seg in segs:
        p = points[seg]
        best: Match | None = None
        fits: dict[float, CircleFit | None] = {}  # a fit depends on the segment and the radius alone
        for j, R, h, H, HPH in in_range:
            if R not in fits:
                fits[R] = fit_circle(p, R, sigma)
            fit = fits[R]
            if fit is None or fit.rms > rms_max:
                continue
            nu = _innovation(fit.centre, h, "circle")
            S = HPH + fit.cov
            d2 = float(nu @ np.linalg.solve(S, nu))
            if _associated(nu, "circle", d2, gate, assoc) and (best is None or d2 < best.d2):
                best = Match("circle", j, fit.centre, h, H, fit.cov, d2)
        for j, w in enumerate(lmap.walls):
            face = on_face(p, pose, w)  # the wall's round end caps are not its line: their points are left out
            fit = fit_line(p[face], sigma) if int(face.sum()) >= 3 else None
            if fit is not None and fit.rms <= rms_max and fit.extent[1] - fit.extent[0] >= min_wall_len:
                h, H, _ = predict_wall(pose, w)
                z = np.array([fit.rho, fit.alpha])
                nu = _innovation(z, h, "wall")
                S = H @ P @ H.T + fit.cov
                d2 = float(nu @ np.linalg.solve(S, nu))
                if _associated(nu, "wall", d2, gate, assoc) and (best is None or d2 < best.d2):
                    best = Match("wall", j, z, h, H, fit.cov, d2)
        if best is not None:
            cands.append(best)
    for m in sorted(cands, key=lambda m: m.d2):  # each landmark once: the best-fitting segment wins
        if (m.kind, m.index) not in taken:
            taken.add((m.kind, m.index))
            out.append(m)
    return out


# ---------------------------------------------------------------- global localisation: the scan against the map

class GlobalMatch(NamedTuple):
    """The pose (x, y, theta) [m, m, rad] whose scan fits the map best, its score (the mean robust squared distance
    [m^2] of the scan's points from the map's surfaces) and the share of the points within ``inlier_m`` of a
    surface; ``unique``: no pose far from it (beyond twice the grid step) scores nearly as well, and the landmarks
    its points lie on pin all three degrees of freedom (:func:`pins_pose`)."""

    pose: np.ndarray
    score: float
    inliers: float
    unique: bool


def map_distance(q: np.ndarray, lmap: Map) -> np.ndarray:
    """[m] distance of the world points ``q`` (..., 2) to the nearest landmark surface of ``lmap`` (a circle's rim,
    a wall's faces and caps: the capsule of ``common.obstacles.WallObstacle``); inf for an empty map."""
    d = np.full(q.shape[:-1], np.inf)
    for cx, cy, R in lmap.circles:
        d = np.minimum(d, np.abs(np.hypot(q[..., 0] - cx, q[..., 1] - cy) - R))
    for w in lmap.walls:
        e = w.b - w.a
        L2 = float(e @ e)
        s = np.clip(((q[..., 0] - w.a[0]) * e[0] + (q[..., 1] - w.a[1]) * e[1]) / L2, 0.0, 1.0)
        dist = np.hypot(q[..., 0] - (w.a[0] + s * e[0]), q[..., 1] - (w.a[1] + s * e[1]))
        d = np.minimum(d, np.abs(dist - w.h))
    return d


def global_match(points: np.ndarray, lmap: Map, pose0: np.ndarray, bound_m: float, bound_rad: float,
                 step_m: float = 0.02, step_rad: float = 0.01, clip_m: float = 0.05, inlier_m: float = 0.02,
                 max_points: int = 120) -> GlobalMatch | None:
    """Global localisation within (``bound_m``, ``bound_rad``) of ``pose0``: every pose of a grid (``step_m``,
    ``step_rad``) is scored by the scan's base-frame ``points`` (k, 2) put in the world through it,

    .. math:: J(p, \\theta) = \\frac{1}{k} \\sum_i \\min(d(p + R(\\theta) z_i)^2, c^2)

    with d the distance to the map's nearest surface (:func:`map_distance`) and c = ``clip_m`` (a point of an
    unmapped object costs c^2 whatever it is); the best pose is refined on a grid of half the steps around it.
    At most ``max_points`` points, evenly spaced in ray order. None without points or without landmarks. One point
    landmark leaves the rotation about it undetermined (``unique`` False): a wall or a second landmark pins it."""
    if lmap.empty or points.shape[0] < 3:
        return None
    z = points[np.linspace(0, points.shape[0] - 1, min(max_points, points.shape[0])).astype(int)]
    x0, y0, th0 = (float(v) for v in pose0)

    def scores(xs: np.ndarray, ys: np.ndarray, ths: np.ndarray) -> np.ndarray:
        out = np.empty((ths.size, xs.size, ys.size))
        for i, th in enumerate(ths):
            c, s = math.cos(th), math.sin(th)
            wx, wy = c * z[:, 0] - s * z[:, 1], s * z[:, 0] + c * z[:, 1]  # rotated points (k,)
            q = np.empty((xs.size, ys.size, z.shape[0], 2))
            q[..., 0] = xs[:, None, None] + wx[None, None, :]
            q[..., 1] = ys[None, :, None] + wy[None, None, :]
            out[i] = np.minimum(map_distance(q, lmap) ** 2, clip_m**2).mean(axis=-1)
        return out

    nm, nr = int(math.ceil(bound_m / step_m)), int(math.ceil(bound_rad / step_rad))
    xs = x0 + step_m * np.arange(-nm, nm + 1)
    ys = y0 + step_m * np.arange(-nm, nm + 1)
    ths = th0 + step_rad * np.arange(-nr, nr + 1)
    J = scores(xs, ys, ths)
    i, j, k = np.unravel_index(int(np.argmin(J)), J.shape)
    best = float(J[i, j, k])
    # uniqueness: no pose beyond two steps (in position or heading) scoring within 20 % of the best
    ti, xj, yk = np.meshgrid(np.arange(ths.size), np.arange(xs.size), np.arange(ys.size), indexing="ij")
    far = (np.abs(ti - i) > 2) | (np.hypot(xj - j, yk - k) > 2)
    unique = not bool(np.any(far & (J <= 1.2 * best + 1e-12)))
    # refine around the best on a grid of half the steps
    xs2 = xs[j] + 0.5 * step_m * np.arange(-2, 3)
    ys2 = ys[k] + 0.5 * step_m * np.arange(-2, 3)
    ths2 = ths[i] + 0.5 * step_rad * np.arange(-2, 3)
    J2 = scores(xs2, ys2, ths2)
    i2, j2, k2 = np.unravel_index(int(np.argmin(J2)), J2.shape)
    pose = np.array([xs2[j2], ys2[k2], wrap(float(ths2[i2]))])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    q = np.column_stack((pose[0] + c * z[:, 0] - s * z[:, 1], pose[1] + s * z[:, 0] + c * z[:, 1]))
    on = map_distance(q, lmap) <= inlier_m
    return GlobalMatch(pose, float(J2[i2, j2, k2]), float(np.mean(on)), unique and pins_pose(q[on], lmap, inlier_m))


def pins_pose(q: np.ndarray, lmap: Map, inlier_m: float, min_points: int = 5) -> bool:
    """Whether the landmarks that the world points ``q`` (k, 2) lie on (at least ``min_points`` each within
    ``inlier_m`` [m] of its surface) fix a planar pose: two circles, a circle and a wall, or two walls that are not
    parallel (|sin| of their angle > 0.3). One circle leaves the rotation about it free, one wall the shift along
    it."""
    circles = sum(int(np.count_nonzero(np.abs(np.hypot(q[:, 0] - cx, q[:, 1] - cy) - R) <= inlier_m) >= min_points)
                  for cx, cy, R in lmap.circles)
    seen_walls = []
    for w in lmap.walls:
        d = map_distance(q, Map(np.zeros((0, 3)), (w,)))
        if int(np.count_nonzero(d <= inlier_m)) >= min_points:
            seen_walls.append(w.phi)
    if circles >= 2 or (circles >= 1 and seen_walls):
        return True
    return any(abs(math.sin(a - b)) > 0.3 for i, a in enumerate(seen_walls) for b in seen_walls[i + 1:])
