"""The frames of the robot (docs/method.md, "Frames and notation"): world, base, the arm's shoulder frame on its mount.

The world frame has its origin at shoulder height, z up. The base pose from odometry (or ground truth) is
(x, y, theta) [m, m, rad]. The base position r_b is the point on the arm's joint-1 axis at shoulder height::

    r_b = (x, y, 0) + Rz(theta) (mount_x, mount_y, 0)

and the arm's shoulder frame (the frame of ``common.puma560`` and ``rt_arm.ik``) sits at r_b, rotated by
psi = theta + mount_yaw about z (``mount_xy``, ``mount_yaw``: ``PlantParams``). A world point r maps to the
shoulder frame as Rz(psi)^T (r - r_b), and back as r_b + Rz(psi) p.

Scalar functions for the nodes (one pose per call, plain ``math``); :func:`base_positions` is the vectorised
form for the telemetry scene and the figures (poses as rows).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Pose = Sequence[float] | np.ndarray  #: (x, y, theta) [m, m, rad]


def wrap_angle(a: float) -> float:
    """``a`` [rad] wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def base_position(pose: Pose, mount_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """r_b [m] (world): r_b = (x, y, 0) + Rz(theta) (mount_x, mount_y, 0), for pose = (x, y, theta)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    mx, my = mount_xy
    return np.array([x + c * mx - s * my, y + s * mx + c * my, 0.0])


def base_positions(poses: np.ndarray, mount_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """r_b [m] (n, 3) for poses (n, 3) [m, m, rad]: :func:`base_position` of every row."""
    poses = np.atleast_2d(poses)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    mx, my = mount_xy
    return np.column_stack([poses[:, 0] + c * mx - s * my, poses[:, 1] + s * mx + c * my, np.zeros(len(poses))])


def world_to_base(r_world: np.ndarray, pose: Pose, mount_xy: tuple[float, float] = (0.0, 0.0),
                  mount_yaw: float = 0.0) -> np.ndarray:
    """A world point r [m] in the shoulder frame [m]: Rz(psi)^T (r - r_b), psi = theta + mount_yaw [rad]."""
    d = np.asarray(r_world, dtype=float) - base_position(pose, mount_xy)
    psi = float(pose[2]) + mount_yaw
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


def base_to_world(r_base: np.ndarray, pose: Pose, mount_xy: tuple[float, float] = (0.0, 0.0),
                  mount_yaw: float = 0.0) -> np.ndarray:
    """A shoulder-frame point p [m] in the world [m]: r_b + Rz(psi) p (the inverse of :func:`world_to_base`)."""
    p = np.asarray(r_base, dtype=float)
    psi = float(pose[2]) + mount_yaw
    c, s = math.cos(psi), math.sin(psi)
    r_b = base_position(pose, mount_xy)
    return np.array([r_b[0] + c * p[0] - s * p[1], r_b[1] + s * p[0] + c * p[1], p[2]])


def rotate_to_base(v_world: np.ndarray, theta: float, mount_yaw: float = 0.0) -> np.ndarray:
    """A world *vector* (e.g. r_dgb) [m] in shoulder-frame axes: Rz(theta + mount_yaw)^T v."""
    psi = theta + mount_yaw
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], v_world[2]])
