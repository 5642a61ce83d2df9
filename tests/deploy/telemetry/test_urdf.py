"""The generated URDF against the one model: Pinocchio's URDF parser must give common.puma560's kinematics."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from common import puma560
from common.params import PlantParams
from deploy.telemetry import urdf


def _model(tmp_path, plant=None) -> pin.Model:
    return pin.buildModelFromUrdf(str(urdf.write_urdf(tmp_path / "robot.urdf", plant)))


def _random_q(rng, n):
    lo, hi = puma560.Q_LIMITS[:, 0], puma560.Q_LIMITS[:, 1]
    return lo + (hi - lo) * rng.random((n, 6))


@pytest.mark.parametrize("mount_xy, mount_yaw", [((0.0, 0.0), 0.0), ((0.12, -0.05), 0.4)])
def test_forward_kinematics_equals_the_model(tmp_path, mount_xy, mount_yaw):
    plant = PlantParams(mount_xy=mount_xy, mount_yaw=mount_yaw)
    model = _model(tmp_path, plant)
    assert model.nq == 6 and tuple(model.names[1:]) == puma560.JOINT_NAMES
    data = model.createData()
    f6, fs = model.getFrameId(urdf.LINKS[5]), model.getFrameId(urdf.SHOULDER)
    c, s = math.cos(mount_yaw), math.sin(mount_yaw)
    T_mount = np.array([[c, -s, 0, mount_xy[0]], [s, c, 0, mount_xy[1]], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    ref = puma560.build_model()  # the one model: its DH frames dh_1..dh_6
    ref_data = ref.createData()
    for q in _random_q(np.random.default_rng(7), 50):
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(ref, ref_data, q)
        np.testing.assert_allclose(data.oMf[fs].homogeneous, T_mount, atol=1e-12)
        np.testing.assert_allclose(data.oMf[f6].homogeneous, T_mount @ puma560.forward(q), atol=1e-9)
        # every intermediate DH frame too: DH frame i is dh_link(i) in link_(i+1)
        for i in range(6):
            T = data.oMf[model.getFrameId(urdf.LINKS[i])].homogeneous @ puma560.dh_link(i).homogeneous
            T_dh = ref_data.oMf[ref.getFrameId(puma560.FRAME_NAMES[i])].homogeneous
            np.testing.assert_allclose(T, T_mount @ T_dh, atol=1e-9)


def test_limits_and_dynamics_come_from_the_model(tmp_path):
    model = _model(tmp_path)
    np.testing.assert_allclose(model.lowerPositionLimit, puma560.Q_LIMITS[:, 0])
    np.testing.assert_allclose(model.upperPositionLimit, puma560.Q_LIMITS[:, 1])
    np.testing.assert_allclose(model.effortLimit, PlantParams().tau_max)
    data = model.createData()
    for q in _random_q(np.random.default_rng(3), 20):  # the inertials: the same gravity torques
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, q), puma560.gravity(q), atol=1e-9)


def test_visual_geometry_has_the_real_sizes():
    plant = PlantParams(base_radius=0.35)
    root = ET.fromstring(urdf.urdf_text(plant))
    links = {el.get("name"): el for el in root.iter("link")}
    assert set(links) == {urdf.ROOT, urdf.SHOULDER, *urdf.LINKS}
    for name, el in links.items():
        assert el.findall("visual"), f"{name} has no visual geometry"
    body = links[urdf.ROOT].find("visual/geometry/cylinder")
    assert float(body.get("radius")) == pytest.approx(0.35)  # the base's radius from the parameters
    upper_arm = links["link_2"].find("visual/geometry/box")
    assert float(upper_arm.get("size").split()[0]) == pytest.approx(puma560.a2)
    forearm = [float(c.get("length")) for c in links["link_4"].iter("cylinder")]
    assert max(forearm) + urdf.RADIUS["wrist"] == pytest.approx(puma560.d4)
    pedestal = links[urdf.SHOULDER].find("visual/origin")
    z_floor = -urdf.PEDESTAL
    assert float(pedestal.get("xyz").split()[2]) > z_floor  # above the floor, below the shoulder
