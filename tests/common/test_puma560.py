"""The Puma 560 model: closed-form kinematics, the Pinocchio model, gravity, inertia, drive constants.

The reference computations here are written out independently of common/puma560.py: a generic
standard-DH product, the gravity torque from the link masses and centres of mass, and the joint-space
inertia from link Jacobians.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import puma560 as P

# The docs/robot.md table, typed in again (not imported) so a typo in the module shows up here.
TABLE_D = [0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0]
TABLE_A = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
TABLE_ALPHA = [math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0]
TABLE_MASS = [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]
TABLE_COM = [[0, 0, 0], [-0.3638, 0.006, 0.2275], [-0.0203, -0.0141, 0.070], [0, 0.019, 0], [0, 0, 0], [0, 0, 0.032]]
TABLE_I = [[0, 0.35, 0], [0.13, 0.524, 0.539], [0.066, 0.086, 0.0125], [1.8e-3, 1.3e-3, 1.8e-3],
           [0.3e-3, 0.4e-3, 0.3e-3], [0.15e-3, 0.15e-3, 0.04e-3]]
TABLE_G = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]
TABLE_JM = [200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6]

POSES = {"qz": P.qz, "qr": P.qr, "qs": P.qs, "qn": P.qn}
joint_vectors = st.tuples(*(st.floats(float(lo), float(hi)) for lo, hi in P.Q_LIMITS)).map(np.array)


def dh_frames(q) -> list[np.ndarray]:
    """T_00, T_01, ..., T_06 by multiplying A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha) matrices."""
    T = np.eye(4)
    out = [T]
    for th, d, a, al in zip(q, TABLE_D, TABLE_A, TABLE_ALPHA):
        ct, st_, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        A = np.array([[ct, -st_ * ca, st_ * sa, a * ct],
                      [st_, ct * ca, -ct * sa, a * st_],
                      [0.0, sa, ca, d],
                      [0.0, 0.0, 0.0, 1.0]])
        T = T @ A
        out.append(T)
    return out


def link_jacobians(q) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per link k (1..6): CoM position, linear and angular Jacobians (3x6), rotation of DH frame k."""
    F = dh_frames(q)
    out = []
    for k in range(1, 7):
        c = F[k][:3, :3] @ np.array(TABLE_COM[k - 1]) + F[k][:3, 3]
        Jv, Jw = np.zeros((3, 6)), np.zeros((3, 6))
        for j in range(k):  # joint j+1 turns about z of frame j
            z, o = F[j][:3, 2], F[j][:3, 3]
            Jv[:, j] = np.cross(z, c - o)
            Jw[:, j] = z
        out.append((c, Jv, Jw, F[k][:3, :3]))
    return out


def hand_gravity(q) -> np.ndarray:
    """g_j = sum_k m_k g (z_{j-1} x (c_k - o_{j-1}))_z: the torque holding the links against gravity."""
    return np.array([sum(TABLE_MASS[k] * 9.81 * Jv[2, j] for k, (_, Jv, _, _) in enumerate(link_jacobians(q)))
                     for j in range(6)])


def test_forward_matches_dh_products_at_named_poses():
    for name, q in POSES.items():
        assert np.allclose(P.forward(q), dh_frames(q)[6], atol=1e-12), name


@settings(max_examples=200, deadline=None)
@given(joint_vectors)
def test_forward_matches_dh_products(q):
    T = dh_frames(q)[6]
    assert np.allclose(P.forward(q), T, atol=1e-12)
    assert np.allclose(P.wrist_centre(q), dh_frames(q)[4][:3, 3], atol=1e-12)


def test_zero_pose_geometry():
    # upper arm along x, forearm straight up, shoulder offset d3 along -y
    assert np.allclose(P.wrist_centre(P.qz), [P.a2 + P.a3, -P.d3, P.d4])
    # frame 6 z (approach) points up at qz, along the forearm
    assert np.allclose(P.forward(P.qz)[:3, 2], [0, 0, 1])


@settings(max_examples=200, deadline=None)
@given(joint_vectors)
def test_wrist_centre_stays_within_reach_constants(q):
    p = P.wrist_centre(q)
    assert np.linalg.norm(p) <= P.REACH_MAX + 1e-12
    assert math.hypot(p[0], p[1]) >= P.REACH_MIN_CYL - 1e-12


def test_reach_constants():
    assert P.REACH_MAX == pytest.approx(0.877, abs=1e-3)
    assert P.REACH_MIN_CYL == pytest.approx(0.15005)
    # full stretch (q3 at -atan2(d4, a3)) reaches REACH_MAX
    q = np.array([0.3, 0.2, -math.atan2(P.d4, P.a3), 0, 0, 0])
    assert np.linalg.norm(P.wrist_centre(q)) == pytest.approx(P.REACH_MAX, abs=1e-12)


def test_pinocchio_frames_match_dh_frames():
    model = P.build_model()
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(P.Q_LIMITS[:, 0], P.Q_LIMITS[:, 1])
        pin.framesForwardKinematics(model, data, q)
        F = dh_frames(q)
        assert np.allclose(data.oMf[model.getFrameId(P.FRAME_6)].homogeneous, P.forward(q), atol=1e-12)
        for i, name in enumerate(P.FRAME_NAMES):
            assert np.allclose(data.oMf[model.getFrameId(name)].homogeneous, F[i + 1], atol=1e-12)


@pytest.mark.parametrize("name", list(POSES))
def test_gravity_matches_hand_derivation(name):
    q = POSES[name]
    g_hand = hand_gravity(q)
    g = P.gravity(q)
    assert g.shape == (6,)
    assert np.allclose(g, g_hand, atol=1e-9)
    assert g[0] == pytest.approx(0.0, abs=1e-12)  # vertical joint-1 axis: no gravity torque


def test_gravity_joint_2_and_3_closed_form_at_zero_pose():
    # At qz the upper arm lies along x_0 and the forearm points up. The joint-2 and joint-3 axes are
    # horizontal (along -y_0), so the torques are sums of m g (horizontal lever arm along x_0).
    g = 9.81
    m2, m3, m4, m5, m6 = TABLE_MASS[1:]
    a2, a3 = 0.4318, 0.0203
    x2 = a2 + TABLE_COM[1][0]  # link 2 CoM: frame 2 axes = frame 0 axes at qz
    # frame 3 at qz has the axes of frame 0 (origin at x = a2 + a3): its CoM's y and z offsets are
    # along the joint axes or vertical, so only x matters.
    x3 = a2 + a3 + TABLE_COM[2][0]
    x_wrist = a2 + a3  # links 4..6: x4 = x5 = x6 = x0 at q4 = q5 = q6 = 0; their CoM offsets are vertical
    x4 = x_wrist + TABLE_COM[3][0]
    x5 = x_wrist + TABLE_COM[4][0]
    x6 = x_wrist + TABLE_COM[5][0]
    lever_sum = m2 * x2 + m3 * x3 + m4 * x4 + m5 * x5 + m6 * x6
    tau2 = g * lever_sum  # positive joint 2 lifts the arm; holding it needs +tau
    tau3 = g * (m3 * (x3 - a2) + m4 * (x4 - a2) + m5 * (x5 - a2) + m6 * (x6 - a2))
    gq = P.gravity(P.qz)
    assert gq[1] == pytest.approx(tau2, rel=1e-12)
    assert gq[2] == pytest.approx(tau3, rel=1e-9)


def test_mass_matrix_matches_link_jacobians():
    model = P.build_model()
    data = model.createData()
    rng = np.random.default_rng(2)
    for q in [P.qz, P.qn, *rng.uniform(P.Q_LIMITS[:, 0], P.Q_LIMITS[:, 1], size=(5, 6))]:
        M_hand = np.diag([jm * g**2 for jm, g in zip(TABLE_JM, TABLE_G)])
        for k, (_, Jv, Jw, R) in enumerate(link_jacobians(q)):
            I_world = R @ np.diag(TABLE_I[k]) @ R.T
            M_hand += TABLE_MASS[k] * Jv.T @ Jv + Jw.T @ I_world @ Jw
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.allclose(M, M_hand, atol=1e-10)


def test_masses_armature_limits_and_friction():
    model = P.build_model()
    assert model.nq == model.nv == 6
    assert [model.inertias[j].mass for j in range(1, 7)] == pytest.approx(TABLE_MASS)
    expected_armature = [jm * g**2 for jm, g in zip(TABLE_JM, TABLE_G)]
    assert model.armature == pytest.approx(expected_armature)
    assert P.ARMATURE == pytest.approx(expected_armature)
    assert np.degrees(P.Q_LIMITS[:, 1]) == pytest.approx([160, 110, 135, 266, 100, 266])
    assert np.allclose(P.Q_LIMITS[:, 0], -P.Q_LIMITS[:, 1])
    assert model.upperPositionLimit == pytest.approx(P.Q_LIMITS[:, 1])
    assert np.all(P.COULOMB_POS > 0) and np.all(P.COULOMB_NEG < 0) and np.all(P.VISCOUS > 0)
    assert P.VISCOUS[1] == pytest.approx(0.817e-3 * 107.815**2)
    assert P.COULOMB_NEG[0] == pytest.approx(-0.435 * 62.6111)
    assert np.allclose(model.gravity.linear, [0, 0, -9.81])


def test_build_model_returns_independent_copies():
    m1 = P.build_model()
    m1.armature[:] = 0.0
    assert P.build_model().armature == pytest.approx(P.ARMATURE)
