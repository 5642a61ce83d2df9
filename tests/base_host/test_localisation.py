"""Laser landmark localisation (issue 14): the fits, the matching and the filter on synthetic scans with range
noise and outliers, the coasting cases, and a closed loop where the base's coordination runs on the corrected
pose while its odometry drifts."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from base_host import landmarks
from base_host.ekf import PoseEkf, increment
from base_host.landmarks import CircleFit, fit_circle, fit_line, landmark_map, match_scan, scan_points, segments
from base_host.localisation import Localiser
from common.messages import Scan
from common.obstacles import CircleObstacle, WallObstacle
from common.params import LocalisationParams

L = LocalisationParams(landmarks=True)
fixture_ok = settings(suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)


def arc(centre, radius, a0, a1, n, noise, rng):
    a = np.linspace(a0, a1, n)
    r = radius + noise * rng.standard_normal(n)
    return np.column_stack((centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)))


# ---------------------------------------------------------------- fits

@given(st.floats(0.4, 3.0), st.floats(-math.pi, math.pi), st.floats(0.05, 0.3), st.integers(0, 2**31))
@settings(deadline=None, max_examples=60)
def test_circle_fit_finds_the_centre_within_millimetres_with_noise(dist, bearing, radius, seed):
    """The visible half-arc (facing the laser) of a disc with 5 mm range noise: the centre within 4 sigma of
    its own covariance and within 1.5 cm; the covariance is honest (not orders of magnitude too small)."""
    rng = np.random.default_rng(seed)
    c = np.array([dist * math.cos(bearing), dist * math.sin(bearing)])
    half = math.asin(min(1.0, radius / dist)) if dist > radius else math.pi / 2
    n = max(5, int(2 * half / math.radians(0.5)))
    facing = bearing + math.pi
    pts = arc(c, radius, facing - 0.8 * math.pi / 2, facing + 0.8 * math.pi / 2, n, 0.005, rng)
    fit = fit_circle(pts, radius, 0.005)
    assert fit is not None
    err = fit.centre - c
    assert float(np.hypot(*err)) < 0.015
    assert float(err @ np.linalg.solve(fit.cov, err)) < 4.0**2


def test_circle_fit_ignores_outliers():
    """Six stray returns 10 cm inside a 40-point arc move the centre by under 3 mm; without the refit they would
    move it by about a centimetre."""
    rng = np.random.default_rng(3)
    c = np.array([1.5, 0.2])
    pts = arc(c, 0.1, math.pi - 1.2, math.pi + 1.2, 40, 0.003, rng)
    pts[5:11] = pts[5:11] + np.array([0.1, 0.0])
    fit = fit_circle(pts, 0.1, 0.005)
    assert fit is not None and float(np.hypot(*(fit.centre - c))) < 0.003


def test_line_fit_with_noise_and_outliers():
    """A wall face 1.2 m away at 30 degrees, 5 mm noise, 5 % of the points 20 cm off: rho within 3 mm,
    alpha within 5 mrad, the normal pointing away from the laser."""
    rng = np.random.default_rng(5)
    alpha, rho = math.radians(30), 1.2
    n, t = np.array([math.cos(alpha), math.sin(alpha)]), np.array([-math.sin(alpha), math.cos(alpha)])
    s = np.linspace(-1.0, 1.0, 200)
    pts = rho * n + s[:, None] * t + 0.005 * rng.standard_normal((200, 1)) * n
    pts[::20] -= 0.2 * n
    fit = fit_line(pts, 0.005)
    assert fit is not None
    assert abs(fit.rho - rho) < 0.003 and abs(fit.alpha - alpha) < 0.005
    assert fit.extent[1] - fit.extent[0] > 1.9


def _reference_fit_circle(p, radius, sigma_min, iters=8):
    """The circle fit as first written (issue 14): Gauss-Newton with numpy's 2x2 determinant, solve and inverse;
    the fit the scalar one of ``base_host.landmarks`` must reproduce."""
    k = p.shape[0]
    if k < 3:
        return None
    m = p.mean(axis=0)
    u = m / max(float(np.linalg.norm(m)), 1e-9)
    c = m + radius * u
    for _ in range(iters):
        d = p - c
        rr = np.hypot(d[:, 0], d[:, 1])
        if np.any(rr < 1e-9):
            return None
        res = rr - radius
        J = -d / rr[:, None]
        JtJ = J.T @ J
        if np.linalg.det(JtJ) <= 1e-9 * float(np.trace(JtJ)) ** 2:
            return None
        step = np.linalg.solve(JtJ, -J.T @ res)
        c = c + step
        if float(np.hypot(*step)) < 1e-7:
            break
    d = p - c
    rr = np.hypot(d[:, 0], d[:, 1])
    res = rr - radius
    J = -d / np.maximum(rr, 1e-9)[:, None]
    rms = float(np.sqrt(np.mean(res**2)))
    s2 = max(float(res @ res) / max(k - 2, 1), sigma_min**2)
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(cov))):
        return None
    return CircleFit(c, cov, rms, k)


def _segment(kind, rng, n, noise, dist, bearing, radius, span):
    """Points a laser at the origin might put in one segment: an arc of a circle facing it, a straight face, two
    arcs run together, scattered clutter, or a few points on one line through the start of the fit."""
    c = np.array([dist * math.cos(bearing), dist * math.sin(bearing)])
    if kind == "arc":
        return arc(c, radius, bearing + math.pi - span / 2, bearing + math.pi + span / 2, n, noise, rng)
    if kind == "face":
        t = np.array([-math.sin(bearing), math.cos(bearing)])
        return c + np.linspace(-span, span, n)[:, None] * t + noise * rng.standard_normal((n, 1)) * c / dist
    if kind == "two":
        a = arc(c, radius, bearing + math.pi - span / 2, bearing + math.pi, n // 2 + 2, noise, rng)
        c2 = c + 2.2 * radius * np.array([-math.sin(bearing), math.cos(bearing)])
        return np.vstack((a, arc(c2, radius, bearing + math.pi, bearing + math.pi + span / 2, n // 2 + 2, noise,
                                 rng)))
    if kind == "clutter":
        return c + 0.1 * rng.standard_normal((n, 2))
    return np.outer(np.linspace(0.5, 1.5, n), c)  # collinear with the origin


@given(st.sampled_from(["arc", "face", "two", "clutter", "line"]), st.integers(3, 120),
       st.floats(0.0, 0.02), st.floats(0.3, 6.0), st.floats(-math.pi, math.pi), st.floats(0.03, 0.4),
       st.floats(0.05, 3.0), st.integers(0, 2**31))
@settings(deadline=None, max_examples=300)
def test_the_circle_fit_reproduces_the_reference_gauss_newton(kind, n, noise, dist, bearing, radius, span, seed):
    """The fit with scalar 2x2 algebra (finding 15: numpy's 2x2 linear algebra was most of its cost) against the
    fit as first written, on arcs, faces, merged arcs, clutter and degenerate lines, with and without the outlier
    refits: the same verdict (a fit or None), the centre within 1e-9 m, rms and covariance to 1e-6 relative (the
    covariance's terms to 1e-12 of its largest)."""
    rng = np.random.default_rng(seed)
    p = _segment(kind, rng, n, noise, dist, bearing, radius, span)
    new, old = landmarks._fit_circle(p, radius, 0.005), _reference_fit_circle(p, radius, 0.005)
    assert (new is None) == (old is None), (new, old)
    if new is not None:
        np.testing.assert_allclose(new.centre, old.centre, rtol=0, atol=1e-9)
        np.testing.assert_allclose(new.rms, old.rms, rtol=1e-6, atol=1e-12)
        # relative to the matrix: an off-diagonal term that is zero in exact arithmetic comes out as 0.0 or as
        # 5e-15 (beside diagonal terms of 0.7: CI found it), whichever order the sums ran in
        np.testing.assert_allclose(new.cov, old.cov, rtol=1e-6, atol=1e-12 * np.abs(old.cov).max())
        assert new.n == old.n


def _reference_match_scan(points, segs, pose, P, lmap, sigma, gate, rms_max, range_max, min_wall_len=0.2):
    """``match_scan`` as first written: every segment fitted anew for every circle in range, with the reference
    fit (and its outlier refits); the walls as now."""
    def fit(p, radius):
        f = _reference_fit_circle(p, radius, sigma)
        keep = np.ones(p.shape[0], dtype=bool)
        for _ in range(landmarks.TRIM_ROUNDS):
            if f is None:
                return None
            k2 = landmarks._inliers(np.hypot(*(p - f.centre).T) - radius, sigma)
            if np.array_equal(k2, keep) or k2.sum() < 3:
                break
            keep = k2
            f = _reference_fit_circle(p[keep], radius, sigma)
        return f

    cands = []
    for seg in segs:
        p = points[seg]
        best = None
        for j, (cx, cy, R) in enumerate(lmap.circles):
            h, H = landmarks.predict_circle(pose, np.array([cx, cy]))
            if float(np.hypot(*h)) > range_max:
                continue
            f = fit(p, float(R))
            if f is None or f.rms > rms_max:
                continue
            nu = f.centre - h
            d2 = float(nu @ np.linalg.solve(H @ P @ H.T + f.cov, nu))
            if d2 <= gate and (best is None or d2 < best.d2):
                best = landmarks.Match("circle", j, f.centre, h, H, f.cov, d2)
        if lmap.walls:
            f = fit_line(p, sigma)
            if f is not None and f.rms <= rms_max and f.extent[1] - f.extent[0] >= min_wall_len:
                for j, w in enumerate(lmap.walls):
                    h, H, _ = landmarks.predict_wall(pose, w)
                    z = np.array([f.rho, f.alpha])
                    nu = z - h
                    nu[1] = landmarks.wrap(float(nu[1]))
                    d2 = float(nu @ np.linalg.solve(H @ P @ H.T + f.cov, nu))
                    if d2 <= gate and (best is None or d2 < best.d2):
                        best = landmarks.Match("wall", j, z, h, H, f.cov, d2)
        if best is not None:
            cands.append(best)
    out, taken = [], set()
    for m in sorted(cands, key=lambda m: m.d2):
        if (m.kind, m.index) not in taken:
            taken.add((m.kind, m.index))
            out.append(m)
    return out


def _field(rng, n_circles, radii, wall):
    """A random landmark field round the origin: circles of the given radii 0.5 to 5 m away (some overlapping
    in bearing, so one hides another), optionally a wall."""
    obs = []
    for _ in range(n_circles):
        d, b = rng.uniform(0.5, 5.0), rng.uniform(-math.pi, math.pi)
        obs.append(CircleObstacle((d * math.cos(b), d * math.sin(b)), float(rng.choice(radii))))
    if wall:
        y = rng.uniform(-3.0, -0.8)
        obs.append(WallObstacle((-4.0, y), (4.0, y + rng.uniform(-1.0, 1.0)), thickness=0.1))
    return obs


@given(st.integers(1, 5), st.sampled_from([(0.1,), (0.1, 0.25), (0.05, 0.1, 0.3)]), st.booleans(),
       st.booleans(), st.floats(0.0, 0.05), st.integers(0, 2**31))
@settings(fixture_ok, max_examples=120)
def test_matching_with_one_fit_per_radius_accepts_what_a_fit_per_circle_accepted(cast, n_circles, radii, wall,
                                                                                   stranger, outliers, seed):
    """Random scans (one to five mapped circles of one to three radii, a wall, an unmapped disc, random outlier
    returns, a pose guess centimetres off): matching with a segment's circle fit shared by the circles of its
    radius (finding 15) accepts exactly the landmarks, with the same measurements, that fitting each segment anew
    for every circle accepted, and never one it refused."""
    rng = np.random.default_rng(seed)
    obs = _field(rng, n_circles, radii, wall)
    seen = obs + ([CircleObstacle((rng.uniform(-3, 3), rng.uniform(1.0, 3.0)), 0.18)] if stranger else [])
    truth = (0.0, 0.0, float(rng.uniform(-math.pi, math.pi)))
    sc = cast(truth, seen, noise=0.005, rng=rng)
    if outliers:
        r = sc.ranges.copy()
        bad = rng.random(r.size) < outliers
        r[bad] = rng.uniform(0.1, 6.0, bad.sum())
        sc = Scan(sc.angle_min, sc.angle_step, r, sc.range_max)
    pts = scan_points(sc, 0.05)
    segs = segments(pts, L.segment_gap, L.min_points)
    guess = np.array(truth) + np.array([rng.normal(0, 0.01), rng.normal(0, 0.01), rng.normal(0, 0.003)])
    P = np.diag([0.01, 0.01, 0.005]) ** 2
    lmap = landmark_map(tuple(obs))
    args = (pts, segs, guess, P, lmap, L.range_noise, L.gate, L.rms_max, 8.0)
    new, old = match_scan(*args), _reference_match_scan(*args)
    assert [(m.kind, m.index) for m in new] == [(m.kind, m.index) for m in old]
    for a, b in zip(new, old, strict=True):
        np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.R, b.R, rtol=1e-6, atol=1e-15)
        assert a.d2 == pytest.approx(b.d2, rel=1e-6, abs=1e-9)


def test_a_segment_is_fitted_once_per_radius_not_once_per_circle(cast, monkeypatch):
    """Three mapped circles of one radius in view, the fault suite's layout: each segment is fitted as a circle
    once, not once for each of the three (finding 15: most fits were of circles the segment could not be), and
    all three are still matched."""
    obs = [CircleObstacle((x, -0.15), 0.1) for x in (1.5, 4.0, 6.5)]
    pose = (2.5, -0.6, 0.0)
    sc = cast(pose, obs, noise=0.005, rng=np.random.default_rng(4))
    pts = scan_points(sc, 0.05)
    segs = segments(pts, L.segment_gap, L.min_points)
    assert len(segs) == 3
    calls = []
    fit = landmarks.fit_circle
    monkeypatch.setattr(landmarks, "fit_circle", lambda p, *a: calls.append(len(p)) or fit(p, *a))
    ms = match_scan(pts, segs, np.array(pose), np.diag([0.01, 0.01, 0.005]) ** 2, landmark_map(tuple(obs)),
                    L.range_noise, L.gate, L.rms_max, 8.0)
    assert sorted(m.index for m in ms) == [0, 1, 2]
    assert len(calls) == len(segs), f"{len(calls)} circle fits for {len(segs)} segments"


@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=200))
def test_the_median_of_the_outlier_test_is_numpys(values):
    a = np.array(values)
    assert landmarks._median(a) == float(np.median(a))


def test_fits_refuse_too_few_points():
    assert fit_circle(np.zeros((2, 2)), 0.1, 0.005) is None
    assert fit_line(np.zeros((2, 2)), 0.005) is None


# ---------------------------------------------------------------- matching

CIRCLE = CircleObstacle((1.5, 0.0), 0.1)
WALL = WallObstacle((-1.0, -1.2), (10.0, -1.2), thickness=0.1)


def matches(cast, pose, obstacles, mapped, noise=0.005, seed=0, P=None, guess=None):
    sc = cast(pose, obstacles, noise=noise, rng=np.random.default_rng(seed))
    pts = scan_points(sc, 0.05)
    segs = segments(pts, L.segment_gap, L.min_points)
    P = np.diag([0.01, 0.01, 0.005]) ** 2 if P is None else P
    g = np.array(pose if guess is None else guess, dtype=float)
    return match_scan(pts, segs, g, P, landmark_map(tuple(mapped)), L.range_noise, L.gate, L.rms_max, 8.0)


def test_circle_and_wall_are_matched_and_an_unknown_object_is_not(cast):
    """The map's circle and wall are both found from a pose guess 1 cm, 3 mrad off; a disc that is not in the
    map (0.25 m radius, out of any gate) is left alone."""
    stranger = CircleObstacle((0.0, 1.5), 0.25)
    ms = matches(cast, (0.0, 0.0, 0.1), [CIRCLE, WALL, stranger], [CIRCLE, WALL], guess=(0.01, -0.005, 0.103))
    assert sorted(m.kind for m in ms) == ["circle", "wall"]


def test_a_landmark_hidden_by_another_is_not_matched(cast):
    """A map circle right behind another (seen from the laser) is hidden: only the front one is matched, never
    the back one from the front one's arc."""
    front, back = CircleObstacle((1.0, 0.0), 0.1), CircleObstacle((2.0, 0.0), 0.1)
    ms = matches(cast, (0.0, 0.0, 0.0), [front, back], [front, back])
    assert [(m.kind, m.index) for m in ms] == [("circle", 0)]


def test_a_partly_hidden_landmark_gives_its_centre_from_the_visible_arc(cast):
    """A circle half hidden behind a nearer one: its arc is a segment of its own and its centre comes out within
    1 cm (or it is not used at all); never a fused wrong centre."""
    front, back = CircleObstacle((0.8, 0.05), 0.05), CircleObstacle((2.0, 0.0), 0.15)
    ms = matches(cast, (0.0, 0.0, 0.0), [front, back], [front, back], noise=0.003)
    assert ("circle", 0) in [(m.kind, m.index) for m in ms]
    for m in ms:
        c = np.array([front.centre, back.centre][m.index])
        assert float(np.hypot(*(m.z - c))) < 0.01


# ---------------------------------------------------------------- the filter

def drifting_odometry(truth: np.ndarray, scale=0.01, drift=0.002) -> np.ndarray:
    """The odometry of ``truth`` (n, 3) poses: each true body increment scaled by (1 + scale), heading drifting
    ``drift`` [rad] per metre travelled (sim_plant.sensors.Odometry's model)."""
    out = [truth[0].copy()]
    for a, b in zip(truth[:-1], truth[1:], strict=True):
        dx, dy, dth = increment(tuple(a), tuple(b))
        d = math.hypot(dx, dy)
        o = out[-1]
        th = o[2]
        c, s = math.cos(th), math.sin(th)
        k = 1.0 + scale
        out.append(np.array([o[0] + k * (c * dx - s * dy), o[1] + k * (s * dx + c * dy), th + dth + drift * d]))
    return np.array(out)


def run_filter(cast, obstacles, truth, odom, noise=0.005, outliers=0.0, mapped=None, t_scan=None, L=L):
    """Feed 5 Hz odometry and 10 Hz scans (from the truth) to a Localiser; returns it and the estimates."""
    loc = Localiser(landmark_map(tuple(obstacles if mapped is None else mapped)), L, 0.05, 0.5)
    rng = np.random.default_rng(11)
    ests = []
    for k in range(len(truth)):
        t = 0.1 * k
        if k % 2 == 0:
            e = loc.odometry(tuple(odom[k]), t)
            ests.append((k, e))
        if t_scan is None or t_scan(t):
            sc = cast(tuple(truth[k]), obstacles, noise=noise, rng=rng)
            if outliers:
                r = sc.ranges.copy()
                bad = rng.random(r.size) < outliers
                r[bad] = rng.uniform(0.1, 3.0, bad.sum())
                sc = Scan(sc.angle_min, sc.angle_step, r, sc.range_max)
            loc.scan(sc, t)
    return loc, ests


def straight_past(n=200, v=0.04):
    """A base driving 0.4 m/s along x for 20 s (10 Hz samples), 0.8 m from a landmark at x = 4."""
    x = v * np.arange(n)
    return np.column_stack((x, -0.8 + 0.0 * x, 0.0 * x))


@pytest.mark.parametrize("outliers", [0.0, 0.02])
def test_the_filter_removes_the_drift_of_a_circle_landmark_with_noise_and_outliers(cast, outliers):
    """8 m past a disc: the odometry ends > 8 cm off; the estimate stays within 1 cm all along and ends within
    5 mm, with 5 mm range noise and, in the second case, 2 % of the rays random outliers."""
    truth = straight_past()
    odom = drifting_odometry(truth)
    loc, ests = run_filter(cast, [CircleObstacle((4.0, 0.0), 0.1)], truth, odom, outliers=outliers)
    errs = np.array([math.hypot(e.x - truth[k, 0], e.y - truth[k, 1]) for k, e in ests])
    odom_end = math.hypot(*(odom[-2, :2] - truth[-2, :2]))
    assert odom_end > 0.08
    assert errs.max() < 0.01 and errs[-1] < 0.005, (errs.max(), errs[-1])
    assert loc.counts["matched"] > 150
    assert loc.counts["estimates_coast"] <= 2 < loc.counts["estimates"], "fused estimates are not counted coasting"
    assert loc.counts["map_mismatch"] == 0 and not loc.mismatch, "a false alarm on a world that is the map"
    assert all(math.isfinite(v) for _, e in ests for v in (e.x, e.y, e.theta, e.std_x, e.std_theta))


def test_a_wall_corrects_the_heading_and_the_distance_to_it(cast):
    """Alongside a wall the heading drift and the drift across the wall are removed (along it nothing can be)."""
    truth = straight_past()
    odom = drifting_odometry(truth, drift=0.005)
    loc, ests = run_filter(cast, [WALL], truth, odom)
    k, e = ests[-1]
    assert e.landmarks > 0
    assert abs(e.theta - truth[k, 2]) < 0.002 < abs(odom[k, 2] - truth[k, 2])
    assert abs(e.y - truth[k, 1]) < 0.005 < abs(odom[k, 1] - truth[k, 1])


@pytest.mark.parametrize("case", ["no_obstacles", "out_of_range", "hidden", "nan_scan", "silent_laser"])
def test_without_a_landmark_the_filter_coasts_on_odometry_and_says_so(cast, case):
    """No landmark (none in the scenario, none in range, the only one hidden by an unmapped wall, a malformed
    scan, no scans at all): the estimate is the odometry, landmarks = 0 in every estimate, coasting counted,
    nothing non-finite."""
    truth = straight_past(100)
    odom = drifting_odometry(truth)
    obstacles = {"no_obstacles": [], "out_of_range": [CircleObstacle((30.0, 30.0), 0.1)],
                 "hidden": [CircleObstacle((1.0, 1.5), 0.1), WallObstacle((-5.0, 0.0), (5.0, 0.0))],
                 "nan_scan": [CIRCLE], "silent_laser": [CIRCLE]}[case]
    mapped = obstacles[:1]
    if case == "nan_scan":
        def cast_nan(pose, obs, **kw):
            sc = cast(pose, obs, **kw)
            return Scan(sc.angle_min, sc.angle_step, np.full(sc.ranges.size, np.nan), sc.range_max)
        loc, ests = run_filter(cast_nan, obstacles, truth, odom, mapped=mapped)
        assert loc.counts["scan_fault"] > 0
    else:
        loc, ests = run_filter(cast, obstacles, truth, odom, mapped=mapped,
                               t_scan=(lambda t: False) if case == "silent_laser" else None)
    assert all(e.landmarks == 0 and e.matched.size == 0 for _, e in ests)
    assert loc.counts["matched"] == 0
    assert loc.counts["estimates_coast"] == loc.counts["estimates"] == len(ests), "coasting is counted, laser or not"
    if case != "silent_laser":
        assert loc.counts["coast"] == loc.counts["scans"] > 0
    k, e = ests[-1]
    assert (e.x, e.y, e.theta) == pytest.approx(tuple(odom[k]), abs=1e-9)
    assert all(math.isfinite(v) for _, e in ests for v in (e.x, e.y, e.theta, e.std_x, e.std_y, e.std_theta))


def test_estimates_name_the_landmarks_they_fused_by_scenario_obstacle_index(cast):
    """Along a wall and past a disc listed after it (index 1, though it is the map's circle 0): every estimate
    with fused measurements names the obstacles they came from, ascending, each once; both are named over the
    run, and nothing else ever is."""
    obstacles = [WALL, CircleObstacle((4.0, 0.0), 0.1)]
    lmap = landmark_map(tuple(obstacles))
    assert (lmap.obstacle("wall", 0), lmap.obstacle("circle", 0)) == (0, 1)
    truth = straight_past()
    loc, ests = run_filter(cast, obstacles, truth, drifting_odometry(truth))
    named: set[int] = set()
    for _, e in ests[1:]:
        ids = e.matched.tolist()
        assert ids == sorted(set(ids)) and set(ids) <= {0, 1}
        assert (e.landmarks > 0) == bool(ids) and e.landmarks >= len(ids)
        named.update(int(i) for i in ids)
    assert named == {0, 1}


def test_the_filter_refuses_a_nonfinite_update_and_keeps_its_state():
    f = PoseEkf((0.0, 0.0, 0.0))
    x0 = f.x.copy()
    assert not f.update(np.array([np.nan, 0.0]), np.eye(2, 3), np.eye(2) * 1e-6)
    assert np.array_equal(f.x, x0)
    f.predict((np.inf, 0.0, 0.0))
    assert np.array_equal(f.x, x0)


def test_scans_wait_for_the_odometry_after_them_and_late_ones_are_dropped(cast):
    """A scan between two odometry samples is fused at the interpolated pose once the later sample is in; a scan
    older than the last odometry is counted late; without odometry at most MAX_HELD scans wait."""
    loc = Localiser(landmark_map((CIRCLE,)), L, 0.05, 0.5)
    sc = cast((0.0, 0.0, 0.0), [CIRCLE], noise=0.0)
    for i in range(6):
        loc.scan(sc, 0.1 * i)
    assert loc.counts["scan_unpaired"] == 2
    loc.odometry((0.0, 0.0, 0.0), 0.0)  # the start: the scan stamped 0.0 is kept, later ones wait
    loc.odometry((0.0, 0.0, 0.0), 0.2)
    assert loc.counts["scans"] == 1  # the one stamped 0.2; 0.3 .. 0.5 wait for the next sample
    loc.scan(sc, 0.1)
    assert loc.counts["scan_late"] == 1


# ---------------------------------------------------------------- knowing when not to trust the map

def run_world(cast, world_at, mapped, truth, odom, noise=0.005):
    """run_filter with a world that may change with time: ``world_at(t)`` -> the obstacles the laser sees."""
    loc = Localiser(landmark_map(tuple(mapped)), L, 0.05, 0.5)
    rng = np.random.default_rng(11)
    ests, alarm = [], []
    for k in range(len(truth)):
        t = 0.1 * k
        if k % 2 == 0:
            ests.append((k, loc.odometry(tuple(odom[k]), t)))
        loc.scan(cast(tuple(truth[k]), world_at(t), noise=noise, rng=rng), t)
        alarm.append(loc.mismatch)
    return loc, ests, np.array(alarm)


@pytest.mark.parametrize("offset", [0.03, 0.10])
def test_a_landmark_off_its_mapped_place_raises_map_mismatch_and_learns_nothing(cast, offset):
    """The real disc 3 cm and 10 cm from its mapped place: the alarm within 1.5 s (one full window), no measurement
    fused, no drift term learned, and the estimate is the odometry (the fallback), never pulled towards the wrong
    map."""
    truth = straight_past()
    odom = drifting_odometry(truth)
    world = [CircleObstacle((4.0 + offset, 0.0), 0.1)]
    loc, ests, alarm = run_world(cast, lambda t: world, [CircleObstacle((4.0, 0.0), 0.1)], truth, odom)
    assert alarm[15:].all() and loc.mismatch  # a full window (1 s) of refused measurements, fused at 5 Hz
    assert loc.counts["map_mismatch"] == 1 and loc.counts["matched"] == 0
    assert loc.counts["mismatch_refused"] > 100  # every scan that associates it (the drift may carry it out)
    assert loc.ekf is not None and np.all(loc.ekf.x[3:] == 0.0), "drift terms learned from refused data"
    k, e = ests[-1]
    assert (e.x, e.y, e.theta) == pytest.approx(tuple(odom[k]), abs=1e-9)


def test_the_alarm_clears_and_the_landmark_is_fused_again_when_the_world_agrees_again(cast):
    """The disc pushed 5 cm aside for 2 s (t in [6, 8) s, someone moved it and put it back): the alarm is raised
    within that time and cleared after it; the landmark is fused again and the estimate ends within 5 mm."""
    truth = straight_past()
    odom = drifting_odometry(truth)
    home, pushed = [CircleObstacle((4.0, 0.0), 0.1)], [CircleObstacle((4.05, 0.0), 0.1)]
    loc, ests, alarm = run_world(cast, lambda t: pushed if 6.0 <= t < 8.0 else home, home, truth, odom)
    assert not alarm[:60].any() and alarm[60:80].any() and not alarm[-50:].any()
    assert loc.counts["map_mismatch"] == 1 and loc.counts["map_mismatch_cleared"] == 1
    k, e = ests[-1]
    assert e.landmarks > 0
    assert math.hypot(e.x - truth[k, 0], e.y - truth[k, 1]) < 0.005


def test_an_unmapped_post_beside_the_landmark_raises_no_alarm_and_the_landmark_still_corrects(cast):
    """A second disc of the landmark's radius 0.3 m beside it, not on the map: never taken for it."""
    truth = straight_past()
    odom = drifting_odometry(truth)
    landmark = CircleObstacle((4.0, 0.0), 0.1)
    world = [landmark, CircleObstacle((4.0, 0.3), 0.1)]
    loc, ests, alarm = run_world(cast, lambda t: world, [landmark], truth, odom)
    assert not alarm.any() and loc.counts["map_mismatch"] == 0
    errs = np.array([math.hypot(e.x - truth[k, 0], e.y - truth[k, 1]) for k, e in ests])
    assert errs.max() < 0.01 and errs[-1] < 0.005


# ---------------------------------------------------------------- global localisation

DISC = CircleObstacle((1.2, -0.15), 0.1)
FLOOR_WALL = WallObstacle((-1.0, -2.0), (4.0, -2.0), 0.1)


@pytest.mark.parametrize("error", [(0.14, 0.14, 0.1), (-0.2, 0.05, -0.08), (0.0, -0.18, 0.12)])
def test_global_match_finds_the_pose_from_a_scan_of_a_disc_and_a_wall(cast, error):
    """Started up to 0.2 m and 0.12 rad off, a scan of the disc and a wall gives the pose to the grid's resolution."""
    from base_host.landmarks import global_match

    truth = np.array([0.0, -0.6, 0.0])
    sc = cast(tuple(truth), [DISC, FLOOR_WALL], noise=0.005, rng=np.random.default_rng(1))
    g = global_match(scan_points(sc, 0.05), landmark_map((DISC, FLOOR_WALL)), truth + np.array(error), 0.25, 0.15)
    assert g is not None and g.unique and g.inliers > 0.9
    assert float(np.hypot(*(g.pose[:2] - truth[:2]))) <= 0.01 and abs(g.pose[2] - truth[2]) <= 0.005


def test_global_match_says_a_lone_disc_does_not_pin_the_pose(cast):
    """One point landmark: every rotation about it explains the scan; the match says so (not unique)."""
    from base_host.landmarks import global_match

    truth = np.array([0.0, -0.6, 0.0])
    sc = cast(tuple(truth), [DISC], noise=0.005, rng=np.random.default_rng(1))
    g = global_match(scan_points(sc, 0.05), landmark_map((DISC,)), truth + np.array([0.14, 0.14, 0.1]), 0.25, 0.15)
    assert g is not None and not g.unique


def test_the_localiser_finds_itself_from_an_unknown_start_before_it_publishes(cast):
    """Odometry starting 0.2 m and 0.1 rad off the truth, start_search (0.25 m, 0.15 rad), a disc and a wall on the
    map: no estimate until the global fix, then the estimate within 5 mm of the truth, and it stays so."""
    Ls = LocalisationParams(landmarks=True, start_search=(0.25, 0.15))
    obstacles = [DISC, FLOOR_WALL]
    loc = Localiser(landmark_map(tuple(obstacles)), Ls, 0.05, 0.5)
    n = 100
    truth = np.column_stack((0.02 * np.arange(n), np.full(n, -0.6), np.zeros(n)))
    err = np.array([0.14, 0.14, 0.1])
    start = truth[0] + err
    odom = drifting_odometry(truth - truth[0], scale=0.0, drift=0.0)  # the truth's motion from the wrong start
    c, s = math.cos(err[2]), math.sin(err[2])
    odom = np.column_stack((start[0] + c * odom[:, 0] - s * odom[:, 1], start[1] + s * odom[:, 0] + c * odom[:, 1],
                            start[2] + odom[:, 2]))
    rng = np.random.default_rng(4)
    ests = []
    for k in range(n):
        if k % 2 == 0:
            ests.append((k, loc.odometry(tuple(odom[k]), 0.1 * k)))
        loc.scan(cast(tuple(truth[k]), obstacles, noise=0.005, rng=rng), 0.1 * k)
    assert ests[0][1] is None, "an estimate before the filter found itself"
    assert loc.counts["global_fix"] == 1 and loc.localised
    got = [(k, e) for k, e in ests if e is not None]
    assert got and got[0][0] <= 4  # found on the first scans
    errs = [math.hypot(e.x - truth[k, 0], e.y - truth[k, 1]) for k, e in got]
    assert max(errs) < 0.005, errs[:5]


def test_a_localiser_that_cannot_find_itself_publishes_nothing_and_says_so(cast):
    """A lone disc with start_search set: the global match stays ambiguous; no estimate ever goes out (the arm and
    the base run on their odometry), and the attempts are counted, at most one a second."""
    Ls = LocalisationParams(landmarks=True, start_search=(0.25, 0.15))
    loc = Localiser(landmark_map((DISC,)), Ls, 0.05, 0.5)
    out = []
    for k in range(40):
        if k % 2 == 0:
            out.append(loc.odometry((0.14, -0.46, 0.1), 0.1 * k))
        loc.scan(cast((0.0, -0.6, 0.0), [DISC], noise=0.005, rng=np.random.default_rng(k)), 0.1 * k)
    assert all(e is None for e in out) and not loc.localised
    assert 2 <= loc.counts["global_ambiguous"] <= 4


def test_a_walls_round_end_caps_are_left_out_of_its_line_fit():
    """Points beside the straight part of a wall count, points on its caps (projected beyond its axis ends) not."""
    from base_host.landmarks import on_face

    w = landmark_map((WallObstacle((1.0, -2.0), (1.0, 1.0), 0.1),)).walls[0]
    pose = np.array([0.5, 0.5, math.pi / 2])  # facing +y: base-frame x is world +y, base-frame y is world -x
    world = np.array([[0.95, 0.0], [0.95, 0.9], [0.98, 1.03], [1.0, 1.05], [0.95, -1.99]])
    base = np.column_stack((world[:, 1] - 0.5, -(world[:, 0] - 0.5)))
    assert on_face(base, pose, w).tolist() == [True, True, False, False, False]
