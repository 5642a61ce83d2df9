import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.obstacles import CircleObstacle, WallObstacle
from sim_plant.base import Base, BaseDynamics
from sim_plant.sensors import Laser, Odometry, noise_streams

N = 720


def laser(obstacles, noise=0.0, seed=0, rays=N, range_max=8.0):
    return Laser(tuple(obstacles), rays, range_max, noise, np.random.default_rng(seed))


def ray_index(bearing, rays=N):
    """Index of the ray at ``bearing`` [rad] in the base frame (angle_min = -pi)."""
    return round((bearing + math.pi) / (2 * math.pi / rays)) % rays


# ---------------------------------------------------------------- laser

@pytest.mark.parametrize("theta", [0.0, math.pi / 2, -2.0])
def test_laser_sees_a_circle_at_its_range_and_bearing(theta):
    las = laser([CircleObstacle((2.0, 1.0), 0.2)])
    x, y = 0.5, -0.5
    r = las.true_ranges(x, y, theta)
    d = math.hypot(2.0 - x, 1.0 - y)
    bearing = math.atan2(1.0 - y, 2.0 - x) - theta
    i = ray_index(bearing)
    assert r[i] == pytest.approx(d - 0.2, abs=2e-3)  # ray within 0.25 deg of the centre line
    assert int(np.argmin(r)) in {(i + k) % N for k in (-1, 0, 1)}
    # the obstacle subtends 2 asin(0.2 / d): only those rays return
    hits = np.count_nonzero(r < 8.0)
    assert hits == pytest.approx(2 * math.asin(0.2 / d) / (2 * math.pi / N), abs=2)


def test_laser_sees_a_wall_at_its_perpendicular_range():
    las = laser([WallObstacle((-20.0, 1.0), (20.0, 1.0), thickness=0.1)])
    r = las.true_ranges(0.0, 0.0, 0.0)
    assert r[ray_index(math.pi / 2)] == pytest.approx(0.95, abs=1e-12)
    assert r.min() == pytest.approx(0.95, abs=1e-12)
    # slanted rays: the near face at y = 0.95
    for deg in (30.0, 60.0, 120.0):
        a = math.radians(deg)
        assert r[ray_index(a)] == pytest.approx(0.95 / math.sin(a), rel=1e-9)
    # nothing behind the base
    assert np.all(r[ray_index(-math.pi / 2) - 50: ray_index(-math.pi / 2) + 50] == 8.0)


def test_laser_sees_a_wall_end_cap():
    las = laser([WallObstacle((1.0, 0.0), (5.0, 0.0), thickness=0.2)])
    r = las.true_ranges(0.0, 0.0, 0.0)
    assert r[ray_index(0.0)] == pytest.approx(0.9, abs=1e-12)  # the round cap of radius 0.1 at (1, 0)


def test_ranges_are_clipped_noise_is_seeded_and_no_return_is_range_max():
    obs = [CircleObstacle((1.0, 0.0), 0.1)]
    a, b = laser(obs, noise=0.01, seed=3), laser(obs, noise=0.01, seed=3)
    s1, s2 = a.scan(0.0, 0.0, 0.0), b.scan(0.0, 0.0, 0.0)
    np.testing.assert_array_equal(s1, s2)
    assert not np.array_equal(s1, laser(obs, noise=0.01, seed=4).scan(0.0, 0.0, 0.0))
    true = a.true_ranges(0.0, 0.0, 0.0)
    hit = true < 8.0
    assert np.all(s1[~hit] == 8.0)
    assert np.all(np.abs(s1[hit] - true[hit]) < 0.06)
    assert np.all((s1 >= 0) & (s1 <= 8.0))


def test_inside_an_obstacle_reads_zero():
    r = laser([CircleObstacle((0.0, 0.0), 0.5)]).true_ranges(0.1, 0.0, 0.0)
    assert np.all(r == 0.0)


circles = st.builds(CircleObstacle, st.tuples(st.floats(-4, 4), st.floats(-4, 4)), st.floats(0.05, 0.5))
walls = st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(-4, 4), st.floats(-4, 4), st.floats(0.02, 0.3)).filter(
    lambda w: math.hypot(w[2] - w[0], w[3] - w[1]) > 0.05).map(lambda w: WallObstacle(w[:2], w[2:4], w[4]))


@given(st.lists(st.one_of(circles, walls), min_size=1, max_size=4), st.floats(-math.pi, math.pi))
@settings(max_examples=25, deadline=None)
def test_every_return_lies_on_the_nearest_surface(obstacles, theta):
    """Oracle: the obstacles' own distance functions (common.obstacles). A ray's end point lies on a surface,
    and the ray is free before it."""
    if any(o.distance((0.0, 0.0)) <= 0.01 for o in obstacles):
        return  # the laser sits inside or on an obstacle: not this property
    las = laser(obstacles, rays=60, range_max=20.0)
    r = las.true_ranges(0.0, 0.0, theta)
    for a, ri in zip(las.angles + theta, r):
        u = np.array([math.cos(a), math.sin(a)])
        if ri < 20.0:
            assert min(o.distance(ri * u) for o in obstacles) == pytest.approx(0.0, abs=1e-7)
        for t in np.linspace(0.0, ri, 16)[:-1]:
            assert min(o.distance(t * u) for o in obstacles) > -1e-9


# ---------------------------------------------------------------- odometry

def drive(scale=0.01, drift=0.002, noise=0.002, v=(0.2, 0.0, 0.0), T=20.0, seed=0):
    odo = Odometry((0.0, 0.0, 0.0), scale, drift, noise, noise, np.random.default_rng(seed))
    base = Base((0.0, 0.0, 0.0), BaseDynamics(0.1, 0.5, 1.0, 0.01), 1e9, on_step=odo.integrate)
    base.command(0.0, *v)
    base.advance_to(T)
    return base, odo


def test_odometry_drifts_at_the_configured_rates():
    base, odo = drive()
    dist = odo.distance
    assert dist == pytest.approx(base.x, rel=1e-9) and dist > 3.9  # straight along x
    x, y, th, vx, vy, w = odo.read()
    # wheel scale error: along-track error ~ scale * distance
    assert x - base.x == pytest.approx(0.01 * dist, abs=0.008)
    # heading drift ~ rate * speed * time = rate * distance; lateral error ~ its integral over the distance
    assert th - base.theta == pytest.approx(0.002 * dist, abs=0.007)
    assert y - base.y == pytest.approx(0.5 * 0.002 * dist * dist, abs=0.008)
    assert vx == pytest.approx(0.2 * 1.01, rel=1e-3) and w == pytest.approx(0.002 * 0.2)


def test_odometry_without_errors_is_exact_and_noise_is_white():
    base, odo = drive(scale=0.0, drift=0.0, noise=0.0, v=(0.1, -0.05, 0.2))
    x, y, th, *_ = odo.read()
    assert (x, y) == pytest.approx((base.x, base.y), abs=1e-9)
    assert math.cos(th - base.theta) == pytest.approx(1.0, abs=1e-12)
    base, odo = drive(scale=0.0, drift=0.0, noise=0.01, v=(0.0, 0.0, 0.0), T=0.1)
    samples = np.array([odo.read()[:2] for _ in range(2000)])
    assert samples.std(axis=0) == pytest.approx([0.01, 0.01], rel=0.1)
    assert abs(np.corrcoef(samples[:-1, 0], samples[1:, 0])[0, 1]) < 0.1


def test_noise_streams_are_independent_and_deterministic():
    a1, b1, c1, d1 = noise_streams(7)
    a2, *_ = noise_streams(7)
    x, y = a1.standard_normal(100), b1.standard_normal(100)
    assert np.array_equal(x, a2.standard_normal(100))
    assert not np.allclose(x, y)
    assert not np.allclose(c1.standard_normal(100), d1.standard_normal(100))
    # the realism streams are extra children: the first two draw as they did with two streams
    two = noise_streams(7, 2)
    assert np.array_equal(two[1].standard_normal(100), noise_streams(7)[1].standard_normal(100))


# ---- realism (docs/sensors.md)

def _laser(real, noise=0.0, seed=3):
    from sim_plant.sensors import LaserRealism

    obstacles = (CircleObstacle((1.5, 0.0), 0.2), WallObstacle((-3.0, -2.0), (3.0, -2.0), 0.1))
    rngs = noise_streams(seed)
    return Laser(obstacles, 720, 8.0, noise, rngs[1], LaserRealism(*real, rngs[3]) if real else None)


def test_laser_dropouts_and_spurious_returns_take_their_share():
    clean = _laser(None).scan(0.0, 0.0, 0.0)
    hit = clean < 8.0
    n = 0
    drop = short = 0.0
    las = _laser((0.1, 0.02, 0.0))
    for _ in range(50):
        r = las.scan(0.0, 0.0, 0.0)
        n += int(hit.sum())
        drop += int(((r == 8.0) & hit).sum())
        short += int((r < clean - 1e-9).sum())
    assert drop / n == pytest.approx(0.1, abs=0.015)
    assert short / (50 * 720) == pytest.approx(0.02, abs=0.005)  # short returns also where nothing is hit
    r = las.scan(0.0, 0.0, 0.0)
    assert np.all((r >= 0) & (r <= 8.0))


def test_mixed_pixels_fall_between_the_near_and_the_far_range_at_edges_only():
    clean = _laser(None).scan(0.0, 0.0, 0.0)
    r = _laser((0.0, 0.0, 1.0)).scan(0.0, 0.0, 0.0)
    changed = np.flatnonzero(np.abs(r - clean) > 1e-9)
    assert changed.size >= 2  # the circle's two edges, at least
    for i in changed:
        lo = min(clean[i - 1], clean[(i + 1) % 720], clean[i])
        hi = max(clean[i - 1], clean[(i + 1) % 720], clean[i])
        assert lo <= r[i] <= hi
        assert max(abs(clean[i] - clean[i - 1]), abs(clean[i] - clean[(i + 1) % 720])) > 0.1


def test_realism_off_draws_nothing_extra():
    """All shares zero: the scan is the one without realism, draw for draw (paper.toml's figures stand)."""
    a, b = _laser((0.0, 0.0, 0.0), noise=0.005), _laser(None, noise=0.005)
    for _ in range(3):
        assert np.array_equal(a.scan(0.1, 0.0, 0.2), b.scan(0.1, 0.0, 0.2))


def _odom(real=None, scale=0.0):
    from sim_plant.sensors import OdomRealism

    rngs = noise_streams(5)
    r = OdomRealism(np.asarray(real[0], dtype=float), *real[1:], rngs[2]) if real else None
    return Odometry((0.0, 0.0, 0.0), scale, 0.0, 0.0, 0.0, rngs[0], r)


def test_odometry_x_and_y_scale_errors_are_separate():
    o = _odom(((0.0, 0.0, 0.0), 0.0, 0.0, 0.3, (0.02, -0.01)), scale=0.01)
    for _ in range(100):
        o.integrate(0.1, 0.0, 0.0, 0.0, 0.01)
    for _ in range(100):
        o.integrate(0.0, 0.1, 0.0, 0.0, 0.01)
    assert o.x == pytest.approx(0.1 * 1.03, rel=1e-9) and o.y == pytest.approx(0.1 * 1.00, rel=1e-9)


def test_odometry_velocity_noise_is_a_random_walk_of_the_stated_size():
    sig, dt, n = 0.01, 0.01, 400
    ends = []
    for seed in range(40):
        from sim_plant.sensors import OdomRealism

        o = Odometry((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, np.random.default_rng(seed),
                     OdomRealism(np.array([sig, sig, 0.0]), 0.0, 0.0, 0.3, (0.0, 0.0),
                                 np.random.default_rng(100 + seed)))
        for _ in range(n):
            o.integrate(0.0, 0.0, 0.0, 0.0, dt)
        ends.append(o.x)
    assert np.std(ends) == pytest.approx(sig * dt * math.sqrt(n), rel=0.35)


def test_wheel_slip_bursts_over_read_the_motion_while_moving_only():
    o = _odom(((0.0, 0.0, 0.0), 2.0, 0.1, 0.3, (0.0, 0.0)))
    for _ in range(1000):
        o.integrate(0.0, 0.0, 0.0, 0.0, 0.01)  # standing: no slip
    assert o.slips == 0 and o.x == 0.0
    for _ in range(1000):
        o.integrate(0.2, 0.0, 0.0, 0.0, 0.01)
    assert 10 <= o.slips <= 35  # about 2 per second over 10 s (a burst lasts 0.3 s)
    assert o.x > 2.0 * 1.001  # slip only ever over-reads
