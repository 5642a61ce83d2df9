"""Base pose between odometry samples (``ArmParams.odometry_compensation``; PAPER.md, Theorem 4.5 remark).

One predictor for both processes, so that they act on the same estimate: the arm (``rt_arm.node``) for the
gripper law and its error estimate, the base (``base_host.node``) for the arm coordination r_dgb = r_dg - r_b.
It is pure (no clock, no I/O) and lives in common so that neither process package imports the other.

The paper's arm believes the base stands still between 5 Hz odometry samples, so the world-frame gripper
error grows by up to |v_b| * 0.2 s before each correction (the 5 Hz peak of Figure 7). With compensation
the arm extrapolates the last odometry sample with the velocity it carries:

.. math::  \\hat x(t) = x_k + v_{x,k} \\tau,\\quad \\hat y(t) = y_k + v_{y,k} \\tau,\\quad
           \\hat\\theta(t) = \\theta_k + \\omega_k \\tau,\\qquad \\tau = \\mathrm{clamp}(t - t_k, 0, \\tau_{max})

with t_k the sample's arrival time on the receiver's own clock [s] (no clock agreement between hosts needed) and
tau_max [s] a bound on the extrapolation (the nodes use ``Safety.odom_stale_s``: older odometry stops the
reference and the base anyway). The arm also asks for the pose one Cartesian period ahead, tau = age + T, where
the command it forms will be reached (``ArmParams.feedforward``).
"""

from __future__ import annotations


def predict_pose(pose: tuple[float, float, float], velocity: tuple[float, float, float], tau: float,
                 tau_max: float) -> tuple[float, float, float]:
    """(x, y [m], theta [rad]) extrapolated by ``tau`` [s] (clamped to [0, tau_max]) at the world-frame
    ``velocity`` (vx, vy [m/s], omega [rad/s])."""
    tau = min(max(tau, 0.0), tau_max)
    return (pose[0] + velocity[0] * tau, pose[1] + velocity[1] * tau, pose[2] + velocity[2] * tau)
