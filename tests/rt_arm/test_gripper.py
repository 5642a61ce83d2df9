import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from common.params import PaperParams
from common.paths import Circle, Line, Sine
from rt_arm.gripper import (
    coordination_factor,
    gripper_update,
    tracking_bound,
    virtual_vehicle,
)

P = PaperParams()
coord = st.floats(-1.5, 1.5, allow_nan=False)
vec3 = st.tuples(coord, coord, st.floats(-0.5, 0.5)).map(np.array)
pose = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))
mount = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
ramps = st.sampled_from([0.0, 0.01, 0.03])


def _dists(r):
    return math.hypot(r[0], r[1]), float(np.linalg.norm(r))


# ---------------------------------------------------------------- coordination factor

@given(r=vec3, w=ramps)
def test_reference_stops_whenever_the_distance_leaves_the_bounds(r, w):
    Pw = PaperParams(C_ramp=w)
    d_cyl, d_sph = _dists(r)
    C = coordination_factor(r, Pw)
    assert 0.0 <= C <= 1.0
    if not (d_cyl > P.R_min and d_sph < P.R_max):
        assert C == 0.0
    elif w == 0.0:
        assert C == 1.0
    elif d_cyl > P.R_min + w and d_sph < P.R_max - w:
        assert C == 1.0


def test_coordination_factor_at_the_bounds():
    assert coordination_factor(np.array([P.R_min, 0.0, 0.0]), P) == 0.0  # strict inequality
    assert coordination_factor(np.array([P.R_min + 1e-9, 0.0, 0.0]), P) == 1.0
    assert coordination_factor(np.array([P.R_max, 0.0, 0.0]), P) == 0.0
    # above the arm: inside R_max but on the singular joint-1 axis side of R_min
    assert coordination_factor(np.array([0.1, 0.0, 0.5]), P) == 0.0
    # the ramp is continuous and monotone across R_min
    Pw = PaperParams(C_ramp=0.02)
    cs = [coordination_factor(np.array([d, 0.0, 0.0]), Pw) for d in np.linspace(0.39, 0.43, 41)]
    assert cs[0] == 0.0 and cs[-1] == 1.0
    assert all(b >= a for a, b in zip(cs, cs[1:]))
    assert max(abs(b - a) for a, b in zip(cs, cs[1:])) < 0.1


# ---------------------------------------------------------------- virtual vehicle

PATHS = [Line((0.6, 0.0, 0.0), (1.1, 0.0, 0.0)), Circle((0.0, 0.0, 0.0), 0.6),
         Sine((0.0, 0.0), 0.25, 1.5, 3.0)]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
@given(s=st.floats(0.0, 1.0), e=st.floats(0.0, 0.5))
def test_C_zero_holds_s_still(path, s, e):
    assert virtual_vehicle(s, 0.0, e, path, P, 1 / 65) == s


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
@given(s=st.floats(0.0, 0.99), C=st.floats(0.0, 1.0), e=st.floats(0.0, 0.5))
def test_reference_moves_forward_at_most_at_v_ref(path, s, C, e):
    dt = 1 / 65
    s1 = virtual_vehicle(s, C, e, path, P, dt)
    assert s <= s1 <= 1.0
    moved = float(np.linalg.norm(path.p(s1) - path.p(s)))
    # Euler step: exact for a line and within curvature error otherwise
    assert moved <= C * P.v_ref * math.exp(-P.alpha * e) * dt * (1 + 1e-3) + 1e-12
    if C > 1e-6:
        assert s1 > s


def test_virtual_vehicle_slows_with_error_and_clamps_at_one():
    line = PATHS[0]  # 0.5 m long: ds/dt = v_ref / 0.5 at zero error
    dt = 1 / 65
    assert virtual_vehicle(0.0, 1.0, 0.0, line, P, dt) == pytest.approx(dt * P.v_ref / 0.5)
    slow = virtual_vehicle(0.0, 1.0, math.log(2) / P.alpha, line, P, dt)
    assert slow == pytest.approx(dt * P.v_ref / 0.5 / 2)
    assert virtual_vehicle(0.9999, 1.0, 0.0, line, P, 1.0) == 1.0
    # the whole line takes its length / v_ref at zero error
    s, k = 0.0, 0
    while s < 1.0:
        s = virtual_vehicle(s, 1.0, 0.0, line, P, dt)
        k += 1
    assert k * dt == pytest.approx(0.5 / P.v_ref, abs=dt)


# ---------------------------------------------------------------- gripper law, Theorem 4.5

@given(r_gb=vec3, r_dgb=vec3, gamma=st.floats(0.01, 0.99))
def test_gripper_update_contracts_towards_a_still_reference(r_gb, r_dgb, gamma):
    r1 = gripper_update(r_gb, r_dgb, gamma)
    assert np.linalg.norm(r_dgb - r1) == pytest.approx((1 - gamma) * np.linalg.norm(r_dgb - r_gb), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(e0=vec3, gamma=st.floats(0.02, 0.9), v_step=st.floats(0.0, 0.01),
       seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300))
def test_discrete_tracking_error_obeys_theorem_4_5(e0, gamma, v_step, seed, n):
    """From any start, with the reference moving at most v T per step, ||e[k]|| stays under the bound."""
    rng = np.random.default_rng(seed)
    r_b = rng.uniform(-1, 1, 3)  # a base standing still: the law in the base frame is the world law shifted
    r_dg = rng.uniform(-1, 1, 3)
    r_g = r_dg - e0
    for k in range(1, n + 1):
        r_gb = gripper_update(r_g - r_b, r_dg - r_b, gamma)
        r_g = r_gb + r_b
        step = rng.normal(size=3)
        norm = np.linalg.norm(step)
        assume(norm > 0)
        r_dg = r_dg + step / norm * v_step * rng.uniform(0, 1)
        e = float(np.linalg.norm(r_dg - r_g))
        assert e <= tracking_bound(float(np.linalg.norm(e0)), k, gamma, v_step) + 1e-9


def _straight_run(feedforward, gamma, v, n, e0, direction, base_v=(0.0, 0.0, 0.0)):
    """The law on a straight path at constant speed v [m/s] (65 Hz), the base moving at base_v [m/s]: errors [m]."""
    T = 1.0 / 65
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    r_dg, r_b = np.zeros(3), np.zeros(3)
    r_g = r_dg - np.asarray(e0, dtype=float)
    errs = []
    for _ in range(n):
        r_next = r_dg + v * T * d
        step = r_next - r_dg if feedforward else None
        r_g = gripper_update(r_g - r_b, r_dg - r_b, gamma, step) + r_b
        r_dg, r_b = r_next, r_b + np.asarray(base_v) * T
        errs.append(float(np.linalg.norm(r_dg - r_g)))
    return errs


@settings(max_examples=30, deadline=None)
@given(e0=vec3, gamma=st.floats(0.02, 0.5), v=st.floats(0.001, 0.2), d=vec3, vb=vec3)
def test_feedforward_leaves_no_steady_state_error_on_a_straight_path(e0, gamma, v, d, vb):
    """Corollary of Theorem 4.5: with the reference's own step fed forward, e[k] = (1 - gamma)^k e[0] exactly (the
    pure exponential, whatever the speed and the base's motion), so the steady-state lag v T / gamma is gone."""
    assume(np.linalg.norm(d) > 1e-3)
    n = 400
    errs = _straight_run(True, gamma, v, n, e0, d, vb)
    e0n = float(np.linalg.norm(e0))
    for k in (1, 10, 100, n):
        assert errs[k - 1] == pytest.approx((1 - gamma) ** k * e0n, abs=1e-9)
        assert errs[k - 1] <= tracking_bound(e0n, k, gamma, 0.0) + 1e-9
    assert errs[-1] < 1e-6 + (1 - gamma) ** n * e0n


@settings(max_examples=30, deadline=None)
@given(gamma=st.floats(0.02, 0.5), v=st.floats(0.001, 0.2), d=vec3)
def test_without_feedforward_the_lag_is_the_old_bound(gamma, v, d):
    """The paper's law on the same path from zero error: the lag rises to v T / gamma (Theorem 4.5's bound) and
    never beyond it; the feed-forward run of the same path stays at zero."""
    assume(np.linalg.norm(d) > 1e-3)
    step, n = v / 65, int(16 / gamma)  # (1 - gamma)^n < 1e-7: the lag has settled
    old = _straight_run(False, gamma, v, n, np.zeros(3), d)
    assert max(old) <= step / gamma * (1 + 1e-9)
    assert old[-1] == pytest.approx(step / gamma, rel=1e-6)
    assert max(_straight_run(True, gamma, v, n, np.zeros(3), d)) < 1e-9


def test_feedforward_off_is_the_paper_law_bit_for_bit():
    rng = np.random.default_rng(3)
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(gripper_update(a, b, 0.05), a + 0.05 * (b - a))
        assert np.array_equal(gripper_update(a, b, 0.05, None), gripper_update(a, b, 0.05))


def test_tracking_bound_is_reached_by_a_steady_reference():
    # a reference moving exactly v T per step in a straight line: the lag tends to v T / gamma
    gamma, step = P.gamma, P.v_ref / 65
    r_g, r_dg = np.zeros(3), np.zeros(3)
    for _ in range(2000):
        r_g = gripper_update(r_g, r_dg, gamma)
        r_dg = r_dg + np.array([step, 0.0, 0.0])
    lag = float(np.linalg.norm(r_dg - r_g))
    assert lag == pytest.approx(step / gamma, rel=1e-6)
    assert lag == pytest.approx(0.0154, abs=5e-4)  # docs/method.md, "Properties claimed": about 1.5 cm
