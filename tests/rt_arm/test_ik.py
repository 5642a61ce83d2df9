"""Closed-form Puma 560 inverse kinematics: round trips, branches, errors, position mode, continuity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from common import puma560 as P
from common.errors import JointLimitError, KinematicsError, SingularError, UnreachableError
from rt_arm import ik

LO, HI = P.Q_LIMITS[:, 0], P.Q_LIMITS[:, 1]
joint_vectors = st.tuples(*(st.floats(float(lo), float(hi)) for lo, hi in P.Q_LIMITS)).map(np.array)
PHI = math.atan2(P.d4, P.a3)


def wrapped(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def pose(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def near_singular(q) -> bool:
    """Independent test of the three singularities: u = 0, full stretch/fold, q5 = 0."""
    c2, c23, s23 = math.cos(q[1]), math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
    u = P.a2 * c2 + P.a3 * c23 - P.d4 * s23
    return abs(u) < 1e-6 or abs(math.sin(q[2] + PHI)) < 1e-5 or abs(math.sin(q[4])) < 1e-6


def dh_chain(q) -> list[np.ndarray]:
    """Poses of DH frames 1..6 in the shoulder frame: the generic products Rz(q_i) A_i (common.puma560.dh_link)."""
    T = np.eye(4)
    out = []
    for i in range(6):
        ct, st = math.cos(q[i]), math.sin(q[i])
        Rz = np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        T = T @ Rz @ P.dh_link(i).homogeneous
        out.append(T)
    return out


def elbow_above_line(q) -> bool:
    """Is the elbow (DH frame 2 origin) above the shoulder-to-wrist line, in the arm plane?"""
    F = dh_chain(q)
    e = F[1][:3, 3]
    x1, z1 = F[0][:3, 0], F[0][:3, 2]
    w = F[3][:3, 3] - P.d3 * z1  # wrist centre moved into the arm plane (the plane of x1 and z0)
    e_h, w_h = e @ x1, w @ x1
    return e[2] > w[2] * e_h / w_h


@settings(max_examples=300, deadline=None)
@given(joint_vectors)
@example(q=np.array((0.0, 0.0, 1.625, 1.0, 6.103515625e-05, 0.0)))
def test_round_trip_over_joint_limits(q):
    T = P.forward(q)
    try:
        S = ik.solutions(T)
    except SingularError:
        assert near_singular(q)
        return
    assert 1 <= len(S) <= 8
    assert np.all(S >= LO) and np.all(S <= HI)
    for s in S:
        assert np.abs(P.forward(s) - T).max() < 1e-9
    # q itself is among them, up to 2 pi; near q5 = 0 only q4 + q6 is well conditioned: q4 and q6 alone carry the
    # rounding of the pose over |sin q5| (q5 = 6.1e-5 gave them 1.0e-8), so within 1e-3 of it the sum is compared
    if abs(math.sin(q[4])) > 1e-3:
        D = wrapped(S - q)
    else:
        D = np.column_stack([wrapped(S[:, [0, 1, 2, 4]] - q[[0, 1, 2, 4]]), wrapped(S[:, 3] + S[:, 5] - q[3] - q[5])])
    assert np.abs(D).max(axis=1).min() < 1e-8


def test_every_branch_exercised_and_labelled_by_geometry():
    rng = np.random.default_rng(3)
    seen_in_limits = set()
    for _ in range(400):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = P.forward(q)
        br = ik.branches(T, within_limits=False)
        assert len(br) == 8 and len({c for _, c in br}) == 8
        for s, cfg in br:
            assert np.abs(P.forward(s) - T).max() < 1e-9
            assert ik.configuration(s) == cfg
            w = P.wrist_centre(s)
            u = w[0] * math.cos(s[0]) + w[1] * math.sin(s[0])
            assert (cfg.arm == ik.RIGHT) == (u > 0)
            assert (cfg.elbow == ik.UP) == elbow_above_line(s)
            assert (cfg.wrist == 1) == (s[4] > 0)
            if np.all(s >= LO) and np.all(s <= HI):
                seen_in_limits.add(cfg)
    assert len(seen_in_limits) == 8  # every branch also occurs inside the joint limits


def test_default_configuration_home():
    q = ik.Q_HOME
    assert ik.configuration(q) == ik.DEFAULT_CONFIG
    assert np.allclose(P.forward(q), pose(ik.R_FORWARD, [0.6, 0.0, 0.0]), atol=1e-12)
    assert np.all(q >= LO) and np.all(q <= HI)


def test_unreachable_targets_raise():
    beyond = pose(ik.R_FORWARD, [0.7, 0.3, 0.5])  # 0.91 m from the shoulder
    inside_offset = pose(ik.R_FORWARD, [0.05, 0.05, 0.4])  # 0.07 m from the joint-1 axis, < d3
    on_axis = pose(ik.R_FORWARD, [0.0, 0.0, 0.5])
    for T in (beyond, inside_offset, on_axis):
        with pytest.raises(UnreachableError):
            ik.solutions(T)
        with pytest.raises(UnreachableError):
            ik.nearest(T, ik.Q_HOME)
        with pytest.raises(UnreachableError):
            ik.nearest_position(T[:3, 3], ik.Q_HOME)
    fold = [P.d3 * 0.6, P.d3 * 0.8, 0.0]  # u = 0 and v = 0: nearer the shoulder than |a2 - L|
    with pytest.raises((UnreachableError, SingularError)):
        ik.arm_angles(fold, ik.Q_HOME)


def test_singular_targets_raise():
    stretch = np.array([0.3, 0.2, -PHI, 0.1, 0.5, 0.2])
    shoulder = pose(ik.R_FORWARD, [0.0, -P.d3, 0.5])  # cylindrical distance exactly d3: u = 0
    wrist = np.array([0.2, -0.5, 0.3, 0.4, 0.0, -0.3])
    for T in (P.forward(stretch), shoulder, P.forward(wrist)):
        with pytest.raises(SingularError):
            ik.solutions(T)
        with pytest.raises(SingularError):
            ik.nearest(T, ik.Q_HOME)
    with pytest.raises(SingularError):
        ik.nearest_position(P.wrist_centre(stretch), ik.Q_HOME)
    # the wrist singularity does not matter to the position mode: p and R are still met
    T = P.forward(wrist)
    q = ik.nearest_position(T[:3, 3], ik.Q_HOME, R=T[:3, :3])
    assert np.abs(P.forward(q) - T).max() < 1e-9
    assert q[3] == pytest.approx(ik.Q_HOME[3])


def test_nearly_singular_wrist_still_round_trips():
    for q5 in (1e-8, -1e-7, 1e-6, math.pi - 1e-7):
        q = np.array([0.2, -0.5, 0.3, 0.4, q5, -0.3])
        for s in ik.solutions(P.forward(q), within_limits=False):
            assert np.abs(P.forward(s) - P.forward(q)).max() < 1e-9


def test_joint_limit_error_when_every_solution_violates_a_limit():
    p = np.array([0.15, -0.1, -0.6])  # below the shoulder: joint 2 would pass -110 deg
    raw = ik.solutions(pose(ik.R_FORWARD, p), within_limits=False)
    assert not any(np.all(s >= LO) and np.all(s <= HI) for s in raw)
    with pytest.raises(JointLimitError):
        ik.solutions(pose(ik.R_FORWARD, p))
    with pytest.raises(JointLimitError):
        ik.nearest(pose(ik.R_FORWARD, p), ik.Q_HOME)
    with pytest.raises(JointLimitError):
        ik.nearest_position(p, ik.Q_HOME)


def test_non_finite_input_is_refused():
    T = P.forward(ik.Q_HOME)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(KinematicsError):
        ik.nearest(bad, ik.Q_HOME)
    bad = T.copy()
    bad[1, 1] = np.inf
    with pytest.raises(KinematicsError):
        ik.solutions(bad)
    with pytest.raises(KinematicsError):
        ik.nearest(T, [0.0] * 5 + [np.nan])
    with pytest.raises(KinematicsError):
        ik.nearest_position([np.nan, 0.0, 0.0], ik.Q_HOME)


@settings(max_examples=200, deadline=None)
@given(joint_vectors, joint_vectors)
def test_nearest_is_the_closest_solution_inside_limits(q, q_ref):
    T = P.forward(q)
    try:
        n = ik.nearest(T, q_ref)
    except SingularError:
        assert near_singular(q)
        return
    assert np.all(n >= LO) and np.all(n <= HI)
    assert np.abs(P.forward(n) - T).max() < 1e-9
    d_n = np.sum((n - q_ref) ** 2)
    for s in ik.solutions(T):
        for k4 in (-1, 0, 1):
            for k6 in (-1, 0, 1):
                t = s + 2 * np.pi * np.array([0, 0, 0, k4, 0, k6])
                if np.all(t >= LO) and np.all(t <= HI):
                    assert d_n <= np.sum((t - q_ref) ** 2) + 1e-9


def test_nearest_uses_the_wrist_turns():
    q = ik.Q_HOME.copy()
    q[3], q[5] = math.radians(250), math.radians(-200)
    n = ik.nearest(P.forward(q), q)
    assert np.allclose(n, q, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(joint_vectors)
@example(np.array([1.0, 0.0, 1.5625, 0.0, 1e-05, 0.0]))  # q5 = 1e-5: q4 and q6 each 1.1e-8 off, their sum exact
def test_position_mode_meets_p(q):
    p = P.wrist_centre(q)
    try:
        n = ik.nearest_position(p, q, R=P.forward(q)[:3, :3])
    except SingularError:
        assert near_singular(q)
        return
    assert np.abs(P.wrist_centre(n) - p).max() < 1e-9
    assert np.abs(P.forward(n) - P.forward(q)).max() < 1e-9  # R met: q5 = q[4] is inside its limit
    # q_ref = q is itself a solution; near q5 = 0 the wrist is ill conditioned (and both flips are near): q4 and q6
    # alone can be off more than 1e-8 while the pose is met exactly (hypothesis found 1.1e-8 at q5 = 1e-5)
    if abs(math.sin(q[4])) > 1e-3:
        assert np.allclose(n, q, atol=1e-8)
    else:
        assert np.allclose(n[:3], q[:3], atol=1e-8) and abs(n[4]) == pytest.approx(abs(q[4]), abs=1e-8)
    assert np.all(n >= LO) and np.all(n <= HI)


def test_position_mode_default_orientation_across_task_workspace():
    q_ref = ik.Q_HOME
    for az in np.radians([-60, -30, 0, 30, 60]):
        for r in np.linspace(0.4, 0.8, 5):
            for z in np.linspace(-0.31, 0.31, 5):
                p = np.array([r * math.cos(az), r * math.sin(az), z])
                if np.linalg.norm(p) > P.REACH_MAX - 1e-3:
                    continue
                q = ik.nearest_position(p, q_ref)
                assert ik.configuration(q)[:2] == ik.DEFAULT_CONFIG[:2]
                assert np.abs(P.forward(q) - pose(ik.R_FORWARD, p)).max() < 1e-9
                assert np.all(q >= LO) and np.all(q <= HI)


def test_position_mode_clamps_joint_5_when_the_orientation_is_out_of_reach():
    p = np.array([0.6, 0.0, 0.0])
    R_down = np.diag([1.0, -1.0, -1.0])  # gripper down: |q5| > 100 deg with the elbow down
    q = ik.nearest_position(p, ik.Q_HOME, R=R_down)
    assert abs(q[4]) == pytest.approx(P.Q_LIMITS[4, 1])
    assert np.abs(P.wrist_centre(q) - p).max() < 1e-12
    z6 = P.forward(q)[:3, 2]
    angle = math.acos(np.clip(z6 @ R_down[:, 2], -1, 1))
    # nearer the requested approach axis than the unclamped arm pose with the wrist at Q_HOME's
    q_home_wrist = np.r_[q[:3], ik.Q_HOME[3:]]
    assert angle < math.acos(np.clip(P.forward(q_home_wrist)[:3, 2] @ R_down[:, 2], -1, 1))


def follow(points, q0, R=ik.R_FORWARD):
    """Joint paths from nearest() (full pose) and nearest_position() along a sequence of wrist centres."""
    qa, qb = [q0], [q0]
    for p in points:
        qa.append(ik.nearest(pose(R, p), qa[-1]))
        qb.append(ik.nearest_position(p, qb[-1], R=R))
    return np.array(qa[1:]), np.array(qb[1:])


def assert_continuous(Q, points):
    step = np.abs(np.diff(Q, axis=0)).max()
    dp = np.linalg.norm(np.diff(points, axis=0), axis=1).max()
    assert step < 30 * dp  # [rad per m]: away from singularities the joint rates stay bounded
    assert len({ik.configuration(q) for q in Q}) == 1


@pytest.mark.parametrize("start", [ik.Q_HOME, None])
def test_continuity_along_a_line(start):
    points = np.linspace([0.42, -0.35, -0.25], [0.72, 0.3, 0.28], 600)
    q0 = ik.Q_HOME if start is not None else ik.nearest_position(points[0], ik.Q_HOME)
    for Q in follow(points, q0):
        assert_continuous(Q, points)
        assert np.abs(np.array([P.wrist_centre(q) for q in Q]) - points).max() < 1e-9


def test_continuity_along_a_circle():
    t = np.linspace(0, 2 * np.pi, 800)
    points = np.c_[0.6 + 0.15 * np.cos(t), 0.2 * np.sin(t), 0.25 * np.sin(t)]
    for Q in follow(points, ik.Q_HOME):
        assert_continuous(Q, points)
        assert np.allclose(Q[0], Q[-1], atol=1e-6)  # back where it started: no branch or 2 pi slip


def test_continuity_through_wrist_turns():
    # roll joint 6 from 0 to 260 deg: nearest() must follow past pi using the 2 pi shift
    q = ik.Q_HOME.copy()
    qs = []
    for a in np.radians(np.linspace(0, 260, 300)):
        q_t = ik.Q_HOME.copy()
        q_t[5] = a
        q = ik.nearest(P.forward(q_t), q)
        qs.append(q)
    Q = np.array(qs)
    assert np.abs(np.diff(Q, axis=0)).max() < 0.05
    assert Q[-1, 5] == pytest.approx(math.radians(260))


def reachable(p, margin):
    return (math.hypot(p[0], p[1]) >= P.d3 + margin - 1e-12
            and np.linalg.norm(p) <= P.REACH_MAX - margin + 1e-12)


points3 = st.tuples(*(st.floats(-1.2, 1.2) for _ in range(3))).map(np.array)


@settings(max_examples=300, deadline=None)
@given(points3, points3)
def test_clamp_to_workspace_projects_onto_the_reachable_set(p, x):
    c = ik.clamp_to_workspace(p)
    assert reachable(c, 1e-3)
    ik.solutions(pose(np.eye(3), c), within_limits=False)  # reachable: no Unreachable or Singular error
    assert np.allclose(ik.clamp_to_workspace(c), c)  # idempotent
    if reachable(p, 1e-3):
        assert np.allclose(c, p)
    if reachable(x, 1e-3):  # no workspace point is nearer p than the projection
        assert np.linalg.norm(c - p) <= np.linalg.norm(x - p) + 1e-9
