"""The robot in the viewer: the generated URDF (deploy.telemetry.urdf) logged once, then driven by transforms.

:class:`RobotView` logs the URDF's link geometry (static, ``world/<robot>/visual_geometries/<link>/...``,
each visual in its link's named frame) with Rerun's own URDF loader, and sends, per batch of ground-truth
samples, one ``send_columns`` per joint to ``world/transforms``: the joint transforms at the true q
(``UrdfJoint.compute_transform_columns``, parent and child frames set), plus the root transform, the base
pose (x, y, theta) placing ``base_link`` in the scene's frame (``tf#/world``, the implicit frame of the
``world`` entity that the 3-D view looks from).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.urdf import UrdfTree

from common import puma560
from common.params import PlantParams
from deploy.telemetry import urdf

ENTITY_PREFIX = "world"  #: the URDF's entities live under world/<robot>/...
TRANSFORMS = "world/transforms"  #: entity carrying every joint transform and the root transform
WORLD_FRAME = "tf#/world"  #: the implicit frame of the ``world`` entity (the 3-D view's origin)


class RobotView:
    """The URDF of ``plant`` logged to ``rec`` (static); :meth:`send` poses it at times ``t``."""

    def __init__(self, rec: rr.RecordingStream, plant: PlantParams) -> None:
        self.rec = rec
        with tempfile.TemporaryDirectory(prefix="remanip-urdf-") as d:
            path = urdf.write_urdf(Path(d) / f"{urdf.ROBOT}.urdf", plant)
            self.tree = UrdfTree.from_file_path(path, entity_path_prefix=ENTITY_PREFIX)
            self.tree.log_urdf_to_recording(rec)
        self.joints = [self.tree.get_joint_by_name(n) for n in puma560.JOINT_NAMES]

    def send(self, index: list, base: np.ndarray, q: np.ndarray) -> None:
        """Pose the robot at the rows of ``index`` (one TimeColumn): base poses (n, 3) [m, m, rad], q (n, 6) [rad]."""
        n = len(base)
        if n == 0:
            return
        half, zero = 0.5 * base[:, 2], np.zeros(n)
        self.rec.send_columns(TRANSFORMS, indexes=index, columns=rr.Transform3D.columns(
            translation=np.column_stack([base[:, :2], zero]),
            quaternion=np.column_stack([zero, zero, np.sin(half), np.cos(half)]),  # (x, y, z, w) about z
            parent_frame=[WORLD_FRAME] * n, child_frame=[urdf.ROOT] * n))
        for i, joint in enumerate(self.joints):
            self.rec.send_columns(TRANSFORMS, indexes=index,
                                  columns=joint.compute_transform_columns(q[:, i].tolist(), clamp=False))
