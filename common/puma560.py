"""The Puma 560: standard DH kinematics, a Pinocchio model and the drive constants (docs/robot.md, "Puma 560").

Corke and Armstrong-Helouvry's consensus model (Armstrong, Khatib and Burdick 1986), SI units,
standard Denavit-Hartenberg convention. The base frame is the *shoulder frame*: origin at the
intersection of the joint-1 and joint-2 axes, z up along the joint-1 axis (no pedestal, no tool).
Gravity acts along -z of this frame.

DH link i is :math:`A_i = R_z(\\theta_i) T_z(d_i) T_x(a_i) R_x(\\alpha_i)`; frame 6 is the wrist
flange (its origin is the wrist centre, where the joint 4, 5 and 6 axes meet). In Pinocchio joint i
rotates about its own z; joint i+1 sits at the fixed transform :math:`T_z(d_i) T_x(a_i) R_x(\\alpha_i)`
after joint i, which is also where DH frame i (and link i's inertial, given in DH frame i) sits.

Pinocchio is imported where the model is built or used (:func:`build_model`, :func:`gravity`): the constants,
limits, reach and closed-form kinematics need only numpy, so a process that reads them alone (the base, the
launcher, a scenario check) does without it (about 50 MB of RSS and a second of start-up).

Drive constants are joint side: armature :math:`J_m G^2` [kg m^2], viscous friction :math:`B G^2`
[N m s/rad], Coulomb friction :math:`\\tau_C |G|` [N m] with separate positive and negative levels.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio as pin

# --- DH table (standard convention) -------------------------------------------------------------
a2: float = 0.4318  #: [m] upper-arm length
a3: float = 0.0203  #: [m] elbow offset
d3: float = 0.15005  #: [m] shoulder offset (keeps the wrist centre off the joint-1 axis)
d4: float = 0.4318  #: [m] forearm length (elbow to wrist centre)

DH_D = np.array([0.0, 0.0, d3, d4, 0.0, 0.0])  #: [m] d_i
DH_A = np.array([0.0, a2, a3, 0.0, 0.0, 0.0])  #: [m] a_i
DH_ALPHA = np.array([math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0])  #: [rad] alpha_i

# --- inertials, in DH link frames -----------------------------------------------------------------
MASS = np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])  #: [kg] link masses (link 1 massless on purpose)
COM = np.array([  #: [m] centre of mass of link i in DH frame i
    [0.0, 0.0, 0.0],
    [-0.3638, 0.006, 0.2275],
    [-0.0203, -0.0141, 0.070],
    [0.0, 0.019, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.032],
])
INERTIA_DIAG = np.array([  #: [kg m^2] Ixx, Iyy, Izz about the centre of mass, DH frame i axes
    [0.0, 0.35, 0.0],
    [0.13, 0.524, 0.539],
    [0.066, 0.086, 0.0125],
    [1.8e-3, 1.3e-3, 1.8e-3],
    [0.3e-3, 0.4e-3, 0.3e-3],
    [0.15e-3, 0.15e-3, 0.04e-3],
])

# --- drives ---------------------------------------------------------------------------------------
GEAR = np.array([-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686])  #: [-] gear ratio G
JM = np.array([200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6])  #: [kg m^2] motor inertia (motor side)
ARMATURE = JM * GEAR**2  #: [kg m^2] reflected motor inertia, joint side
_B_MOTOR = np.array([1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6])  #: [N m s/rad] motor side
_TC_MOTOR = np.array([[0.395, -0.435], [0.126, -0.071], [0.132, -0.105],
                      [11.2e-3, -16.9e-3], [9.26e-3, -14.5e-3], [3.96e-3, -10.5e-3]])  #: [N m] motor side
VISCOUS = _B_MOTOR * GEAR**2  #: [N m s/rad] joint-side viscous friction
COULOMB_POS = _TC_MOTOR[:, 0] * np.abs(GEAR)  #: [N m] joint-side Coulomb friction for dq > 0 (positive)
COULOMB_NEG = _TC_MOTOR[:, 1] * np.abs(GEAR)  #: [N m] joint-side Coulomb friction for dq < 0 (negative)

# --- limits, poses, reach -------------------------------------------------------------------------
Q_LIMITS = np.radians([[-160.0, 160.0], [-110.0, 110.0], [-135.0, 135.0],
                       [-266.0, 266.0], [-100.0, 100.0], [-266.0, 266.0]])  #: [rad] (lower, upper) per joint
qz = np.zeros(6)  #: [rad] zero angle: upper arm horizontal, forearm up
qr = np.array([0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0])  #: [rad] ready: arm straight up
qs = np.array([0.0, 0.0, -math.pi / 2, 0.0, 0.0, 0.0])  #: [rad] stretch: arm horizontal
qn = np.array([0.0, math.pi / 4, -math.pi, 0.0, math.pi / 4, 0.0])  #: [rad] nominal (joint 3 beyond its limit)

FOREARM = math.hypot(a3, d4)  #: [m] elbow axis to wrist centre
REACH_MAX = math.sqrt((a2 + FOREARM) ** 2 + d3**2)  #: [m] largest wrist-centre distance from the shoulder
REACH_MIN_CYL = d3  #: [m] smallest wrist-centre distance from the joint-1 axis

GRAVITY = 9.81  #: [m/s^2] along -z of the shoulder frame
JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 7))
FRAME_NAMES = tuple(f"dh_{i}" for i in range(1, 7))  #: Pinocchio OP frames at DH frames 1..6
FRAME_6 = FRAME_NAMES[5]


def dh_link(i: int) -> pin.SE3:
    """Fixed part of DH link i (0-based): :math:`T_z(d_i) T_x(a_i) R_x(\\alpha_i)`."""
    import pinocchio as pin

    ca, sa = math.cos(DH_ALPHA[i]), math.sin(DH_ALPHA[i])
    R = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(R, np.array([DH_A[i], 0.0, DH_D[i]]))


@lru_cache(maxsize=1)
def _model() -> pin.Model:
    import pinocchio as pin

    model = pin.Model()
    model.name = "puma560"
    parent, placement = 0, pin.SE3.Identity()
    for i in range(6):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, JOINT_NAMES[i])
        link = dh_link(i)
        inertia_dh = pin.Inertia(float(MASS[i]), COM[i].copy(), np.diag(INERTIA_DIAG[i]))
        model.appendBodyToJoint(jid, link.act(inertia_dh), pin.SE3.Identity())
        model.addFrame(pin.Frame(FRAME_NAMES[i], jid, model.getFrameId(JOINT_NAMES[i]), link, pin.FrameType.OP_FRAME))
        parent, placement = jid, link
    model.lowerPositionLimit = Q_LIMITS[:, 0].copy()
    model.upperPositionLimit = Q_LIMITS[:, 1].copy()
    model.armature = ARMATURE.copy()
    model.damping = VISCOUS.copy()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    return model


def build_model() -> pin.Model:
    """A fresh copy of the Puma 560 Pinocchio model (built once per process, then copied).

    Six revolute joints ``joint_1..joint_6`` (nq = nv = 6), OP frames ``dh_1..dh_6`` at the DH frames,
    armature :math:`J_m G^2`, position limits :data:`Q_LIMITS`, ``damping`` = :data:`VISCOUS`
    (Pinocchio's dynamics ignore it: the plant applies friction itself), gravity -9.81 z.
    """
    import pinocchio as pin

    return pin.Model(_model())


@lru_cache(maxsize=1)
def _model_data() -> tuple[pin.Model, pin.Data]:
    model = _model()
    return model, model.createData()


def gravity(q: np.ndarray) -> np.ndarray:
    """Generalized gravity :math:`g(q)` [N m]: the joint torques that hold the arm still at q [rad]."""
    import pinocchio as pin

    model, data = _model_data()
    return pin.computeGeneralizedGravity(model, data, np.asarray(q, dtype=float)).copy()


def _wrist_terms(q1: float, q2: float, q3: float) -> tuple[float, float, float, float, float, float]:
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    u = a2 * c2 + a3 * c23 - d4 * s23  # [m] reach in the arm plane (along DH x_1)
    v = a2 * s2 + a3 * s23 + d4 * c23  # [m] height
    return c1, s1, c23, s23, u, v


def wrist_centre(q) -> np.ndarray:
    """Wrist-centre position [m] in the shoulder frame (origin of DH frames 4, 5, 6).

    .. math:: p = (c_1 u + s_1 d_3,\\; s_1 u - c_1 d_3,\\; v),\\quad
              u = a_2 c_2 + a_3 c_{23} - d_4 s_{23},\\; v = a_2 s_2 + a_3 s_{23} + d_4 c_{23}
    """
    q1, q2, q3 = (q.tolist() if isinstance(q, np.ndarray) else q)[:3]
    c1, s1, _, _, u, v = _wrist_terms(q1, q2, q3)
    return np.array([c1 * u + s1 * d3, s1 * u - c1 * d3, v])


def _forward_flat(q1: float, q2: float, q3: float, q4: float, q5: float, q6: float) -> list[float]:
    """Rows of T_06, flattened (16 floats)."""
    cos, sin = math.cos, math.sin
    c1, s1 = cos(q1), sin(q1)
    c2, s2 = cos(q2), sin(q2)
    c23, s23 = cos(q2 + q3), sin(q2 + q3)
    c4, s4 = cos(q4), sin(q4)
    c5, s5 = cos(q5), sin(q5)
    c6, s6 = cos(q6), sin(q6)
    u = a2 * c2 + a3 * c23 - d4 * s23
    v = a2 * s2 + a3 * s23 + d4 * c23
    # R_36 = Rz(q4) Ry(-q5) Rz(q6); R_06 = R_03 R_36 with R_03 columns
    # C1 = (c1 c23, s1 c23, s23), C2 = (-s1, c1, 0), C3 = (-c1 s23, -s1 s23, c23)
    r11 = c4 * c5 * c6 - s4 * s6
    r12 = -c4 * c5 * s6 - s4 * c6
    r13 = -c4 * s5
    r21 = s4 * c5 * c6 + c4 * s6
    r22 = -s4 * c5 * s6 + c4 * c6
    r23 = -s4 * s5
    r31 = s5 * c6
    r32 = -s5 * s6
    r33 = c5
    # first and third column of R_03 share the (c23 r1j - s23 r3j) pattern
    x1 = c23 * r11 - s23 * r31
    x2 = c23 * r12 - s23 * r32
    x3 = c23 * r13 - s23 * r33
    return [c1 * x1 - s1 * r21, c1 * x2 - s1 * r22, c1 * x3 - s1 * r23, c1 * u + s1 * d3,
            s1 * x1 + c1 * r21, s1 * x2 + c1 * r22, s1 * x3 + c1 * r23, s1 * u - c1 * d3,
            s23 * r11 + c23 * r31, s23 * r12 + c23 * r32, s23 * r13 + c23 * r33, v,
            0.0, 0.0, 0.0, 1.0]


def forward(q) -> np.ndarray:
    """Pose of DH frame 6 in the shoulder frame, a (4, 4) homogeneous transform [m].

    .. math:: T_{06} = A_1 A_2 A_3 A_4 A_5 A_6,\\quad R_{06} = R_{03}(q_1, q_2, q_3)\\,
              R_z(q_4) R_y(-q_5) R_z(q_6)

    Closed form on floats (a few microseconds), q [rad] of length 6.
    """
    return np.array(_forward_flat(*(q.tolist() if isinstance(q, np.ndarray) else q))).reshape(4, 4)
