"""The robot as a URDF, generated from the one model: common.puma560's DH table, inertials and limits, and
the base's dimensions from :class:`common.params.PlantParams`. Nothing here restates the kinematics.

Frames (the simulation's, docs/method.md, "Frames and notation"): the root link ``base_link`` is the base frame,
at the base centre, at shoulder height (world z = 0), x forward; the viewer places it from the ground-truth
base pose (x, y, theta). A fixed joint ``mount`` puts ``shoulder`` (common.puma560's base frame: origin at
the joint-1 / joint-2 axes' intersection, z up) at ``mount_xy`` [m], yawed by ``mount_yaw`` [rad].

Standard DH to URDF: URDF link ``link_i`` is the frame of revolute joint ``joint_i`` after its rotation,
which is Pinocchio's joint i frame in :func:`common.puma560.build_model`. Joint 1's origin is the
shoulder frame; joint i + 1's origin in ``link_i`` is the fixed part of DH link i,
:math:`T_z(d_i) T_x(a_i) R_x(\\alpha_i)` (``xyz = (a_i, 0, d_i)``, ``rpy = (alpha_i, 0, 0)``), every axis
is z. DH frame i is ``dh_link(i)`` in ``link_i``; DH frame 6 (the wrist flange, whose origin is the
wrist centre, the gripper point r_g) coincides with ``link_6`` because link 6's fixed part is the
identity. Inertials are given in DH frame i, so their ``<origin>`` is that same fixed transform.

Visual geometry (cylinders and boxes of the real sizes; radii and the body height are drawing choices,
:data:`RADIUS`, :data:`BODY_HEIGHT`): the XR4000 body (a cylinder of ``base_radius`` from the floor,
with a box at its front), the pedestal up to the shoulder (0.672 m, docs/robot.md), the shoulder, the
upper arm (a2), the elbow offset (d3), the forearm (d4, a3), the wrist and the flange.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from common import puma560
from common.params import PlantParams
from deploy.telemetry.scene import PEDESTAL

ROBOT = "xr4000_puma560"  #: the URDF's robot name
ROOT = "base_link"  #: root link: the base frame (x, y, theta from the base pose)
SHOULDER = "shoulder"  #: common.puma560's base frame
LINKS = tuple(f"link_{i}" for i in range(1, 7))  #: link_i: joint_i's frame after its rotation
BODY_HEIGHT = 0.40  #: [m] height of the XR4000 body drawn (a drawing choice; the model has none)
#: [m] drawing radii: pedestal, shoulder, upper arm half-width, elbow, forearm, wrist, flange
RADIUS = {"pedestal": 0.09, "shoulder": 0.10, "upper_arm": 0.06, "elbow": 0.07, "forearm": 0.045,
          "wrist": 0.04, "flange": 0.03}
VELOCITY_MAX = 4.0  #: [rad/s] velocity limit written for every joint (URDF needs one; the model has none)
#: URDF materials (rgba in [0, 1]): the arm violet, a hue nothing else in the scene has (the obstacle rings are red,
#: orange and yellow, the reference and laser green), the base blue like its footprint
COLOURS = {"arm": (0.6, 0.35, 0.9, 1.0), "joint": (0.35, 0.35, 0.38, 1.0), "base": (0.157, 0.353, 0.784, 1.0),
           "front": (0.9, 0.9, 0.9, 1.0)}


def _f(*v: float) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of a rotation matrix: :math:`R = R_z(y) R_y(p) R_x(r)`."""
    p = math.asin(-max(-1.0, min(1.0, float(R[2, 0]))))
    if abs(math.cos(p)) > 1e-9:
        return math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0])
    return math.atan2(-R[1, 2], R[1, 1]), p, 0.0


def _origin(parent: ET.Element, xyz=(0.0, 0.0, 0.0), R: np.ndarray | None = None) -> None:
    rpy = (0.0, 0.0, 0.0) if R is None else _rpy(R)
    ET.SubElement(parent, "origin", xyz=_f(*xyz), rpy=_f(*rpy))


def _axis_to(direction: np.ndarray) -> np.ndarray:
    """A rotation taking z onto ``direction`` (a URDF cylinder's axis is its frame's z)."""
    z = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _visual(link: ET.Element, material: str, geometry: tuple, xyz, R: np.ndarray | None = None) -> None:
    v = ET.SubElement(link, "visual")
    _origin(v, xyz, R)
    g = ET.SubElement(v, "geometry")
    kind, *dims = geometry
    if kind == "cylinder":
        ET.SubElement(g, "cylinder", radius=_f(dims[0]), length=_f(dims[1]))
    else:
        ET.SubElement(g, "box", size=_f(*dims))
    ET.SubElement(v, "material", name=material)


def _rod(link: ET.Element, material: str, a, b, radius: float) -> None:
    """A cylinder of ``radius`` [m] from point ``a`` to point ``b`` [m] of the link frame."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    _visual(link, material, ("cylinder", radius, float(np.linalg.norm(b - a))), 0.5 * (a + b), _axis_to(b - a))


def _hub(link: ET.Element, material: str, centre, axis, radius: float, length: float) -> None:
    """A joint housing: a cylinder along ``axis`` centred on ``centre`` (link frame)."""
    _visual(link, material, ("cylinder", radius, length), centre, _axis_to(np.asarray(axis, dtype=float)))


def _inertial(link: ET.Element, i: int) -> None:
    """Link i's inertial (0-based i), given in DH frame i, which sits at ``dh_link(i)`` in ``link_{i+1}``."""
    if puma560.MASS[i] <= 0.0:
        return
    dh = puma560.dh_link(i)
    el = ET.SubElement(link, "inertial")
    _origin(el, dh.act(puma560.COM[i].copy()), dh.rotation)
    ET.SubElement(el, "mass", value=_f(puma560.MASS[i]))
    ixx, iyy, izz = puma560.INERTIA_DIAG[i]
    ET.SubElement(el, "inertia", ixx=_f(ixx), iyy=_f(iyy), izz=_f(izz), ixy="0", ixz="0", iyz="0")


def _arm_visuals(links: list[ET.Element]) -> None:
    """Drawn in each link's frame from the DH constants (points of DH frame i are ``dh_link(i)`` applied)."""
    r, a2, a3, d3, d4 = RADIUS, puma560.a2, puma560.a3, puma560.d3, puma560.d4
    l1, l2, l3, l4, l5, l6 = links
    # link_1: the shoulder turret (z = joint 1) and the joint-2 housing (joint-2 axis = DH z_1 = -y of link_1)
    _hub(l1, "arm", (0.0, 0.0, -0.08), (0.0, 0.0, 1.0), r["shoulder"], 0.16)
    _hub(l1, "joint", (0.0, 0.0, 0.0), puma560.dh_link(0).rotation[:, 2], r["shoulder"] * 0.9, 0.26)
    # link_2 (frame at joint 2, x along the upper arm, z = joint-2 axis): the upper arm to the elbow at (a2, 0, 0)
    _visual(l2, "arm", ("box", a2, 2 * r["upper_arm"], 2 * r["upper_arm"]), (0.5 * a2, 0.0, 0.0))
    _hub(l2, "joint", (a2, 0.0, 0.0), (0.0, 0.0, 1.0), r["elbow"], 0.12)
    # link_3 (frame at the elbow, z = joint-3 axis): the shoulder offset d3 along z, then a3 along x
    _rod(l3, "arm", (0.0, 0.0, 0.0), (0.0, 0.0, d3), r["elbow"])
    _rod(l3, "arm", (0.0, 0.0, d3), (a3, 0.0, d3), r["forearm"])
    # link_4 (frame at DH frame 3's origin, z = joint-4 axis along the forearm): the forearm to the wrist centre
    _rod(l4, "arm", (0.0, 0.0, 0.0), (0.0, 0.0, d4 - r["wrist"]), r["forearm"])
    # link_5 (frame at the wrist centre, z = joint-5 axis): the wrist
    _hub(l5, "joint", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), r["wrist"], 2.2 * r["wrist"])
    # link_6 (= DH frame 6, z = the flange normal): the flange
    _rod(l6, "arm", (0.0, 0.0, 0.0), (0.0, 0.0, 0.06), r["flange"])


def urdf_text(plant: PlantParams | None = None) -> str:
    """The URDF (an XML string) of the XR4000 carrying the Puma 560, for the base of ``plant`` (defaults)."""
    pp = plant or PlantParams()
    robot = ET.Element("robot", name=ROBOT)
    for name, rgba in COLOURS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=_f(*rgba))
    floor = -PEDESTAL
    base = ET.SubElement(robot, "link", name=ROOT)
    _visual(base, "base", ("cylinder", pp.base_radius, BODY_HEIGHT), (0.0, 0.0, floor + 0.5 * BODY_HEIGHT))
    _visual(base, "front", ("box", 0.08, 0.5 * pp.base_radius, 0.04),
            (pp.base_radius - 0.05, 0.0, floor + BODY_HEIGHT + 0.02))
    shoulder = ET.SubElement(robot, "link", name=SHOULDER)
    top = floor + BODY_HEIGHT
    _rod(shoulder, "arm", (0.0, 0.0, top), (0.0, 0.0, -0.16), RADIUS["pedestal"])
    mount = ET.SubElement(robot, "joint", name="mount", type="fixed")
    ET.SubElement(mount, "parent", link=ROOT)
    ET.SubElement(mount, "child", link=SHOULDER)
    c, s = math.cos(pp.mount_yaw), math.sin(pp.mount_yaw)
    _origin(mount, (pp.mount_xy[0], pp.mount_xy[1], 0.0), np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    links = []
    parent, placement = SHOULDER, None
    for i in range(6):
        link = ET.SubElement(robot, "link", name=LINKS[i])
        _inertial(link, i)
        links.append(link)
        j = ET.SubElement(robot, "joint", name=puma560.JOINT_NAMES[i], type="revolute")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=LINKS[i])
        if placement is None:
            _origin(j)
        else:
            _origin(j, placement.translation, placement.rotation)
        ET.SubElement(j, "axis", xyz="0 0 1")
        lo, hi = puma560.Q_LIMITS[i]
        ET.SubElement(j, "limit", lower=_f(lo), upper=_f(hi), effort=_f(pp.tau_max[i]), velocity=_f(VELOCITY_MAX))
        parent, placement = LINKS[i], puma560.dh_link(i)
    _arm_visuals(links)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(path: Path | str, plant: PlantParams | None = None) -> Path:
    """Write :func:`urdf_text` to ``path``; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(urdf_text(plant))
    return p
