"""Laser perception on synthetic scans: closest points, walls, clustering, wrap-around, bad scans."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from base_host.perception import perceive, scan_fault, supported
from common.messages import Scan
from common.obstacles import CircleObstacle, WallObstacle
from common.params import BaseParams

B = BaseParams()
fixture_ok = settings(suppress_health_check=[HealthCheck.function_scoped_fixture])


@fixture_ok
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), st.floats(0.05, 1.2),
       st.floats(-math.pi, math.pi), st.floats(0.05, 0.5), st.sampled_from([0.0, 0.005]))
def test_circle_closest_point_within_a_centimetre(cast, x, y, th, gap, bearing, radius, noise):
    """A disc at a known place: closest point and distance within 1 cm of the truth (1.5 cm with 5 mm
    range noise, inside the field's reach R_U)."""
    if noise and gap > 0.6:
        return
    tol = 0.015 if noise else 0.01
    c = (x + (gap + radius) * math.cos(bearing), y + (gap + radius) * math.sin(bearing))
    obs = CircleObstacle(c, radius)
    seen = perceive(cast((x, y, th), [obs], noise=noise), (x, y, th), B)
    base = np.array([x, y])
    assert seen.fault == "" and seen.p_o is not None and len(seen.points) == 1
    assert np.linalg.norm(seen.p_o - obs.closest_point(base)) < tol
    assert abs(seen.d - obs.distance(base)) < tol
    assert seen.r_ob == pytest.approx(seen.p_o - base, abs=1e-9)


WALL = WallObstacle((0.0, 0.0), (2.0, 0.0), thickness=0.1)


@fixture_ok
@given(st.floats(0.3, 1.7), st.floats(0.1, 1.0), st.floats(-math.pi, math.pi), st.sampled_from([1, -1]),
       st.sampled_from([0.0, 0.005]))
@example(along=1.0, off=0.1, th=1.0234375, where=-1, noise=0.005)  # CI: d 10.5 mm off with noise, inside 1.5 cm
def test_wall_closest_point_within_a_centimetre(cast, along, off, th, where, noise):
    """Along a wall, away from its ends: within 1 cm (1.5 cm with noise, inside R_U); one obstacle, not many."""
    if noise and off > 0.6:
        return
    base = np.array([along, where * off])
    seen = perceive(cast((*base, th), [WALL], noise=noise), (*base, th), B)
    tol = 0.015 if noise else 0.01  # the distance as the point: 1 cm, 1.5 cm with noise (off 0.1 m: d 10.5 mm off)
    assert len(seen.points) == 1
    assert np.linalg.norm(seen.p_o - WALL.closest_point(base)) < tol
    assert abs(seen.d - WALL.distance(base)) < tol


@pytest.mark.parametrize("along", np.linspace(-0.4, 0.4, 17))
@pytest.mark.parametrize("off", [0.2, 0.35, 0.6])
def test_wall_end_leans_towards_the_face_within_the_documented_bound(cast, along, off):
    """At a wall's end the band is one-sided: a few cm of lean (perception docstring); band 0 is exact."""
    base = np.array([along, off])
    scan = cast((*base, 0.3), [WALL])
    truth = WALL.closest_point(base)
    assert np.linalg.norm(perceive(scan, (*base, 0.3), B).p_o - truth) < 0.08 * off  # about 4 degrees
    assert np.linalg.norm(perceive(scan, (*base, 0.3), BaseParams(closest_band=0.0)).p_o - truth) < 0.01
    assert abs(perceive(scan, (*base, 0.3), B).d - WALL.distance(base)) < 0.01


def test_world_frame_uses_the_odometry_pose_but_r_ob_only_its_heading(cast):
    obs = CircleObstacle((1.0, 0.5), 0.2)
    scan = cast((0.2, -0.1, 0.7), [obs])
    a = perceive(scan, (0.2, -0.1, 0.7), B)
    b = perceive(scan, (5.2, 3.9, 0.7), B)  # same scan, odometry drifted by (5, 4)
    assert a.r_ob == pytest.approx(b.r_ob)
    assert b.p_o == pytest.approx(a.p_o + [5.0, 4.0])
    c = perceive(scan, (0.2, -0.1, 0.7 + math.pi / 2), B)  # heading error rotates r_ob
    assert c.r_ob == pytest.approx([-a.r_ob[1], a.r_ob[0]])


def test_two_obstacles_are_two_clusters_nearest_first(cast):
    far, near = CircleObstacle((2.0, 0.0), 0.2), CircleObstacle((0.0, -0.8), 0.1)
    seen = perceive(cast((0.0, 0.0, 0.0), [far, near]), (0.0, 0.0, 0.0), B)
    assert len(seen.points) == 2
    assert seen.points[0] == pytest.approx(near.closest_point(np.zeros(2)), abs=0.01)
    assert seen.points[1] == pytest.approx(far.closest_point(np.zeros(2)), abs=0.01)
    assert seen.d == pytest.approx(near.distance(np.zeros(2)), abs=0.01)


@pytest.mark.parametrize("angle_min", [-math.pi, -math.pi + 0.3, 0.0])
def test_obstacle_across_plus_minus_pi_is_one_cluster(cast, angle_min):
    """Behind the base the scan's first and last rays meet: wrap-around merges them."""
    obs = CircleObstacle((-0.7, 0.0), 0.3)
    seen = perceive(cast((0.0, 0.0, 0.0), [obs], angle_min=angle_min), (0.0, 0.0, 0.0), B)
    assert len(seen.points) == 1
    assert seen.p_o == pytest.approx([-0.4, 0.0], abs=0.005)


def test_wrap_around_does_not_merge_two_obstacles(cast):
    a, b = CircleObstacle((-0.7, 0.35), 0.1), CircleObstacle((-0.7, -0.35), 0.1)
    seen = perceive(cast((0.0, 0.0, 0.0), [a, b]), (0.0, 0.0, 0.0), B)
    assert len(seen.points) == 2


def test_reversed_scan_direction_gives_the_same_obstacle(cast):
    obs = CircleObstacle((0.3, 0.5), 0.1)
    fwd = cast((0.0, 0.0, 0.2), [obs])
    rev = Scan(fwd.angle_min + fwd.angle_step * 719, -fwd.angle_step, fwd.ranges[::-1].copy(), fwd.range_max)
    assert perceive(rev, (0.0, 0.0, 0.2), B).p_o == pytest.approx(perceive(fwd, (0.0, 0.0, 0.2), B).p_o, abs=1e-9)


def test_no_wrap_for_a_partial_scan():
    """A 180 degree scan does not wrap: returns at both ends stay separate obstacles."""
    n = 360
    r = np.full(n, 8.0)
    r[:3] = r[-3:] = 1.0  # angles -pi/2 and +pi/2: 2 m apart
    scan = Scan(angle_min=-math.pi / 2, angle_step=math.pi / n, ranges=r, range_max=8.0)
    assert len(perceive(scan, (0, 0, 0), B).points) == 2


def test_self_hits_and_lone_returns_are_ignored(cast):
    scan = cast((0.0, 0.0, 0.0), [])
    r = scan.ranges.copy()
    r[10:14] = 0.02  # own body: below range_min
    r[200] = 1.5  # one isolated return: noise
    seen = perceive(Scan(scan.angle_min, scan.angle_step, r, scan.range_max), (0.0, 0.0, 0.0), B)
    assert seen.fault == "" and seen.r_ob is None and seen.d == math.inf and len(seen.points) == 0


def test_nothing_in_range_is_free_space_not_a_fault(cast):
    seen = perceive(cast((0.0, 0.0, 0.0), [CircleObstacle((20.0, 0.0), 1.0)]), (0.0, 0.0, 0.0), B)
    assert seen.fault == "" and seen.p_o is None and seen.d == math.inf


@pytest.mark.parametrize("scan, fault", [
    (Scan(0.0, 0.01, np.zeros(0)), "empty"),
    (Scan(0.0, 0.01, np.ones((4, 4))), "shape"),
    (Scan(0.0, 0.0, np.ones(10)), "angles"),
    (Scan(0.0, 0.01, np.ones(1000)), "angles"),  # 1000 rays of 0.01 rad: more than a turn
    (Scan(0.0, 0.01, np.array([1.0, np.nan, 1.0])), "nonfinite"),
    (Scan(float("inf"), 0.01, np.ones(10)), "nonfinite"),
    (Scan(0.0, 0.01, np.ones(10), range_max=0.0), "range_max"),
    (Scan(0.0, 0.01, ["a", "b"]), "type"),  # type: ignore[arg-type]
])
def test_malformed_scans_are_refused_not_raised(scan, fault):
    assert scan_fault(scan) == fault
    seen = perceive(scan, (0.0, 0.0, 0.0), B)
    assert seen.fault == fault and seen.r_ob is None and seen.p_o is None


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=800),
       st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True))
def test_any_scan_never_raises_and_never_gives_nan(ranges, a0, step, rmax):
    seen = perceive(Scan(a0, step, np.array(ranges, dtype=float), rmax), (0.0, 0.0, 0.0), B)
    if seen.p_o is not None:
        assert seen.fault == "" and np.all(np.isfinite(seen.p_o)) and math.isfinite(seen.d)


def test_cluster_gap_separates_and_joins():
    n = 720
    step = 2 * math.pi / n
    r = np.full(n, 8.0)
    r[100:110] = 1.0
    r[112:120] = 1.0  # two rays of dropout, 1.7 cm apart at 1 m: the same obstacle
    r[140:150] = 1.0  # 0.26 m further round: another
    seen = perceive(Scan(-math.pi, step, r, 8.0), (0.0, 0.0, 0.0), B)
    assert sorted(seen.sizes.tolist()) == [10, 18]


UNFILTERED = dataclasses.replace(B, isolated_filter=False)


def test_two_spurious_returns_near_the_base_are_no_obstacle(cast):
    """Two short returns 40 rays apart at 0.15 m (5 cm apart: one cluster): without the filter the nearest
    obstacle, 15 cm from the base centre; with it, nothing (neither is confirmed by a neighbouring ray)."""
    sc = cast((0.0, 0.0, 0.0), [])  # an empty room: every ray at range_max
    sc.ranges[300] = sc.ranges[340] = 0.15
    assert perceive(sc, (0.0, 0.0, 0.0), UNFILTERED).d == pytest.approx(0.15, abs=0.01)
    seen = perceive(sc, (0.0, 0.0, 0.0), B)
    assert seen.fault == "" and seen.r_ob is None and seen.d == math.inf


def test_a_pair_of_neighbouring_spurious_returns_confirm_each_other_once_not_enough(cast):
    sc = cast((0.0, 0.0, 0.0), [])
    sc.ranges[300], sc.ranges[301] = 0.40, 0.42
    assert perceive(sc, (0.0, 0.0, 0.0), UNFILTERED).sizes.tolist() == [2]
    assert perceive(sc, (0.0, 0.0, 0.0), B).r_ob is None


def test_supported_keeps_a_surface_through_one_dropout_and_its_edges():
    """A surface of 10 rays at 1 m with a dropout inside: every return kept, the edges too (two inner
    neighbours); a lone return and a partial scan's neighbours across its ends are not confirmations."""
    n = 720
    a = -math.pi + 2 * math.pi / n * np.arange(n)
    r = np.full(n, 8.0)
    r[100:110] = 1.0
    r[104] = 8.0  # a dropout
    r[400] = 2.0  # alone
    ok = r < 8.0
    keep = supported(r * np.cos(a), r * np.sin(a), ok, 0.15, True)
    assert keep[100:110].tolist() == ok[100:110].tolist()
    assert not keep[400]
    # the ends of a full turn are neighbours; of a partial scan they are not
    r2 = np.full(n, 8.0)
    r2[[0, 1, n - 1]] = 1.0
    ok2 = r2 < 8.0
    x2, y2 = r2 * np.cos(a), r2 * np.sin(a)
    assert supported(x2, y2, ok2, 0.15, True)[[0, 1, n - 1]].all()
    assert not supported(x2, y2, ok2, 0.15, False)[[0, 1, n - 1]].any()


@fixture_ok
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(-math.pi, math.pi), st.floats(0.3, 1.2),
       st.floats(-math.pi, math.pi), st.floats(0.05, 0.5), st.booleans(), st.sampled_from([0.0, 0.005]))
def test_on_an_ideal_scan_the_filter_drops_nothing(cast, x, y, th, gap, bearing, radius, wall, noise):
    """A disc or a wall 0.3 m (the base's radius: nothing outside the robot is nearer) to 1.2 m (twice the field's
    reach R_U) from the base centre, ideal laser (with and without range noise): the same nearest obstacle at the
    same closest point with the filter as without it (why paper and tracking are unchanged), and every obstacle it
    keeps at the same point; all it drops are returns at the far end of a surface seen at grazing incidence, its
    neighbours more than cluster_gap apart: one or two of a cluster, or a cluster of two. (Farther away, at 3 m, a
    wall's small grazing cluster can lose a return and its closest point move by a few centimetres.)"""
    c = (x + (gap + radius) * math.cos(bearing), y + (gap + radius) * math.sin(bearing))
    obs = WallObstacle(c, (c[0] + 1.5, c[1] + 0.5), 0.1) if wall else CircleObstacle(c, radius)
    if obs.distance(np.array([x, y])) < 0.3:
        return
    sc = cast((x, y, th), [obs], noise=noise)
    on, off = perceive(sc, (x, y, th), B), perceive(sc, (x, y, th), UNFILTERED)
    assert on.d == off.d and np.array_equal(on.points[:1], off.points[:1])
    kept = [int(np.flatnonzero(np.all(off.points == p, axis=1))[0]) for p in on.points]  # each kept one, unmoved
    assert all(off.sizes[k] - n <= 2 for k, n in zip(kept, on.sizes, strict=True))
    assert all(off.sizes[k] <= 2 for k in set(range(len(off.sizes))) - set(kept))


def test_realistic_laser_spurious_returns_no_longer_make_obstacles():
    """The plant's own laser with docs/sensors.md's realism (10 % dropouts, 2 % spurious short returns, mixed
    pixels), a disc at (1.2, -0.15), 2000 scans from the base's band beside it: without the filter the nearest
    obstacle is more than 5 cm closer than the disc in dozens of scans (51 when written); with it in none, and
    the disc itself is never lost: within the field's reach (0.6 m) it is seen within 5 cm in every scan."""
    from sim_plant.sensors import Laser, LaserRealism, noise_streams

    disc = CircleObstacle((1.2, -0.15), 0.1)
    short = {True: 0, False: 0}
    lost = 0
    for seed in range(20):
        g = noise_streams(seed)
        laser = Laser((disc,), 720, 8.0, 0.005, g[1], LaserRealism(0.10, 0.02, 0.5, g[3]))
        rng = np.random.default_rng(seed)
        for _ in range(100):
            x, y = float(rng.uniform(0.0, 2.4)), float(rng.uniform(-0.9, -0.45))
            sc = Scan(laser.angle_min, laser.angle_step, laser.scan(x, y, 0.0), 8.0)
            d_true = disc.distance(np.array([x, y]))
            for filt, params in ((True, B), (False, UNFILTERED)):
                seen = perceive(sc, (x, y, 0.0), params)
                if seen.d < d_true - 0.05:
                    short[filt] += 1
                elif filt and d_true < 0.6 and not seen.d < d_true + 0.05:
                    lost += 1
    assert short[False] >= 20, short  # the defect the filter removes is there to remove
    assert short[True] == 0, short
    assert lost == 0
