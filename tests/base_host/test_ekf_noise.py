"""The filter's odometry noise model (base_host.ekf, "Motion"; docs/sensors.md, "Localisation under realistic
odometry"): the motion law and its Jacobians, the odometry's read noise as measurement noise, slip as a random walk
per metre, and the [localisation] keys that set them."""

import math

import numpy as np
import pytest

from base_host.ekf import EkfNoise, PoseEkf, motion, read_noise
from base_host.localisation import ekf_noise
from common.errors import ParamError
from common.obstacles import CircleObstacle
from common.params import LocalisationParams
from tests.base_host.test_localisation import drifting_odometry, run_filter


def test_motion_is_the_docstrings_law_and_its_jacobians_are_its_derivatives():
    x = np.array([0.3, -0.2, 0.4, 0.01, 0.002])
    u = (0.05, -0.02, 0.01)
    x2, F, G = motion(x, u)
    d = math.hypot(u[0], u[1])
    c, s = math.cos(x[2]), math.sin(x[2])
    assert x2[0] == pytest.approx(x[0] + (1 - x[3]) * (c * u[0] - s * u[1]))
    assert x2[1] == pytest.approx(x[1] + (1 - x[3]) * (s * u[0] + c * u[1]))
    assert x2[2] == pytest.approx(x[2] + u[2] - x[4] * d)
    assert np.array_equal(x2[3:], x[3:])
    h = 1e-7
    for j in range(5):
        dx = np.zeros(5)
        dx[j] = h
        assert np.allclose((motion(x + dx, u)[0] - motion(x - dx, u)[0]) / (2 * h), F[:, j], atol=1e-6)
    for j in range(3):
        du = np.zeros(3)
        du[j] = h
        up, um = tuple(np.add(u, du)), tuple(np.subtract(u, du))
        num = (motion(x, up)[0] - motion(x, um)[0]) / (2 * h)
        assert np.allclose(num[:2], G[:2, j], atol=1e-6) and num[2] == pytest.approx(G[2, j] - x[4] * (
            (u[0] * du[0] + u[1] * du[1]) / (d * h) if j < 2 else 0.0), abs=1e-6)


def test_read_noise_is_the_pose_noise_seen_through_the_measurement():
    H = np.array([[-0.8, -0.6, 0.3], [0.6, -0.8, -1.1]])
    got = read_noise(H, 0.0005, 0.001)
    assert np.allclose(got, H @ np.diag([0.0005**2, 0.0005**2, 0.001**2]) @ H.T)
    assert np.allclose(got, got.T) and np.all(np.linalg.eigvalsh(got) >= 0)
    assert not np.any(read_noise(H, 0.0, 0.0))


def test_slip_is_a_random_walk_in_the_distance_and_nothing_at_rest():
    """r_s adds r_s^2 d to the position's variance per increment of length d: a metre in 100 steps adds r_s^2,
    standing still adds nothing."""
    base, slip = EkfNoise(s_0=0.0, q_s=0.0), EkfNoise(s_0=0.0, q_s=0.0, r_s=0.003)
    moved = []
    for nz in (base, slip):
        f = PoseEkf((0.0, 0.0, 0.0), nz)
        for _ in range(100):
            f.predict((0.01, 0.0, 0.0))
        moved.append(f.P[1, 1])
        g = PoseEkf((0.0, 0.0, 0.0), nz)
        p0 = g.P.copy()
        for _ in range(100):
            g.predict((0.0, 0.0, 0.0))
        assert np.allclose(g.P[:2, :2], p0[:2, :2])
    assert moved[1] - moved[0] == pytest.approx(0.003**2, rel=0.05)


def test_the_localisation_keys_set_the_filters_noise_and_bad_values_are_refused():
    L = LocalisationParams(landmarks=True, odom_walk=(6e-5, 3e-5), odom_slip=0.003, odom_read=(5e-4, 4e-4))
    nz = ekf_noise(L)
    assert (nz.s_0, nz.s_th, nz.r_s, nz.o_pos, nz.o_th) == (6e-5, 3e-5, 0.003, 5e-4, 4e-4)
    d = ekf_noise(LocalisationParams())
    assert d == EkfNoise(), "the defaults are the filter's model as it was (tracking's figures do not move)"
    for bad, msg in (({"odom_walk": (-1e-4, 0.0)}, "odom_walk"), ({"odom_read": (0.0,)}, "odom_read"),
                     ({"odom_slip": math.nan}, "odom_slip")):
        with pytest.raises(ParamError, match=msg):
            LocalisationParams(**bad)


def test_read_noise_as_measurement_noise_keeps_the_heading_where_a_random_walk_lets_the_fits_turn_it(cast):
    """A minute driving slowly (5 cm/s) past a disc, 2 % outlier rays, odometry whose reads carry white noise
    (0.5 mm, 0.5 mrad, not integrated): modelled as a random walk per increment (the default) that noise lets the
    heading wander with the fits (about 1.4 mrad RMS); as measurement noise, with the small random walk of the
    velocity noise, the heading stays near the odometry's own (about 0.5 mrad)."""
    x = 2.5 + 0.005 * np.arange(600)
    truth = np.column_stack((x, -0.6 + 0.0 * x, 0.0 * x))
    rng = np.random.default_rng(4)
    odom = drifting_odometry(truth) + rng.standard_normal((len(truth), 3)) * np.array([0.0005, 0.0005, 0.0005])
    obstacles = [CircleObstacle((4.0, 0.0), 0.1)]
    err = []
    for L in (LocalisationParams(landmarks=True),
              LocalisationParams(landmarks=True, odom_walk=(6e-5, 3e-5), odom_read=(0.0005, 0.0005))):
        loc, ests = run_filter(cast, obstacles, truth, odom, outliers=0.02, L=L)
        err.append(math.sqrt(np.mean([(e.theta - truth[k, 2]) ** 2 for k, e in ests])))
    assert err[1] < 0.6 * err[0], err
