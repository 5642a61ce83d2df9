"""Per-joint PID at 1 kHz on the joint set-points (docs/method.md, "The real system's split": 1 kHz joint PID).

For each joint j, at the fixed period dt [s] (the PID is a discrete controller: it always integrates
with its nominal period, also after a late tick):

.. math::

    e_j &= q^{set}_j - q_j \\qquad [rad] \\\\
    I_j &\\leftarrow \\mathrm{clamp}(I_j + k_{i,j} \\, e_j \\, dt, \\pm I_{max,j}) \\qquad [N m] \\\\
    u_j &= k_{p,j} e_j + I_j - k_{d,j} (\\dot q_j - \\dot q^{set}_j) + \\tau^{ff}_j \\\\
    \\tau_j &= \\mathrm{clamp}(u_j, \\pm \\tau_{max,j}) \\qquad [N m]

- derivative on measurement (-kd dq, dq [rad/s] from the encoders), so a 65 Hz step of the set-point
  kicks only the proportional term;
- anti-windup twice over: the integral is clamped to +-i_max, and it is not updated on a step whose
  output saturates while the error pushes further into saturation (conditional integration);
- tau_ff [N m] is an optional feed-forward (the node passes the gravity torque g(q_set) when
  ``ArmParams.gravity_ff``; the paper used plain PID);
- dq_set [rad/s] is an optional set-point velocity (0 when not given, the paper's PID): with
  ``ArmParams.joint_ff`` the node ramps the set-points between Cartesian steps (:class:`SetPointRamp`) and passes
  the ramp's slope, so the derivative term damps the motion *relative to* the set-point instead of dragging the
  joint behind a moving one (without it a ramp at dq costs a lag of kd dq / kp rad until the integral
  makes it up).

The step works on plain Python floats: for 6-vectors that is ~3x faster than numpy ufuncs
(measured by ``python -m deploy.bench.bench_arm``).
"""

from __future__ import annotations

from collections.abc import Sequence

from common.errors import ParamError
from common.params import ArmParams, PlantParams


class JointPID:
    """Six independent PID loops with derivative on measurement, anti-windup and torque saturation.

    ``kp`` [N m/rad], ``ki`` [N m/(rad s)], ``kd`` [N m s/rad], ``i_max`` [N m], ``tau_max`` [N m],
    ``dt`` [s]. ``saturated`` counts joint-steps whose output was clipped to tau_max.
    """

    __slots__ = ("kp", "ki", "kd", "i_max", "tau_max", "dt", "_kidt", "integral", "saturated", "_n")

    def __init__(self, kp: Sequence[float], ki: Sequence[float], kd: Sequence[float], i_max: Sequence[float],
                 tau_max: Sequence[float], dt: float) -> None:
        n = len(kp)
        for name, v in (("ki", ki), ("kd", kd), ("i_max", i_max), ("tau_max", tau_max)):
            if len(v) != n:
                raise ParamError(f"JointPID.{name} must have {n} values like kp, got {len(v)}")
        if not dt > 0:
            raise ParamError(f"JointPID.dt must be > 0 s, got {dt}")
        if any(not t > 0 for t in tau_max):
            raise ParamError(f"JointPID.tau_max must be > 0 N m, got {tuple(tau_max)}")
        self.kp = [float(x) for x in kp]
        self.ki = [float(x) for x in ki]
        self.kd = [float(x) for x in kd]
        self.i_max = [float(x) for x in i_max]
        self.tau_max = [float(x) for x in tau_max]
        self.dt = float(dt)
        self._kidt = [k * self.dt for k in self.ki]
        self._n = n
        self.integral = [0.0] * n  #: [N m] the integral terms I_j
        self.saturated = 0

    @classmethod
    def from_params(cls, arm: ArmParams, plant: PlantParams, pid_hz: float) -> "JointPID":
        """Gains from ``ArmParams``, actuator limits from ``PlantParams.tau_max``, dt = 1 / pid_hz."""
        return cls(arm.kp, arm.ki, arm.kd, arm.i_max, plant.tau_max, 1.0 / pid_hz)

    def reset(self, hold: Sequence[float] | None = None) -> None:
        """Clear the integral terms; with ``hold`` [N m], start them at it instead, clamped to +-i_max: the next
        step on a zero error and velocity then outputs hold (+ tau_ff), a bumpless start on a torque chosen to hold
        the arm (the gravity torque, on a restarted robot)."""
        if hold is None:
            self.integral = [0.0] * self._n
            return
        if len(hold) != self._n:
            raise ParamError(f"JointPID.reset: hold must have {self._n} values, got {len(hold)}")
        self.integral = [min(max(float(h), -m), m) for h, m in zip(hold, self.i_max)]

    def step(self, q_set: Sequence[float], q: Sequence[float], dq: Sequence[float],
             tau_ff: Sequence[float] | None = None, integrate: bool = True,
             dq_set: Sequence[float] | None = None) -> list[float]:
        """One PID step; returns tau [N m] (a new list). Inputs are finite floats (the node checks).

        ``integrate=False`` freezes the integral for this step (e.g. while the plant's brakes hold the arm).
        ``dq_set`` [rad/s]: the set-point velocity (None: 0, the paper's PID).
        """
        kp, kidt, kd, i_max, tau_max, integral = self.kp, self._kidt, self.kd, self.i_max, self.tau_max, self.integral
        tau = [0.0] * self._n
        for j in range(self._n):
            e = q_set[j] - q[j]
            i = integral[j] + kidt[j] * e if integrate else integral[j]
            m = i_max[j]
            if i > m:
                i = m
            elif i < -m:
                i = -m
            u = kp[j] * e + i - kd[j] * dq[j] if dq_set is None else kp[j] * e + i - kd[j] * (dq[j] - dq_set[j])
            if tau_ff is not None:
                u += tau_ff[j]
            tm = tau_max[j]
            if u > tm:
                u = tm
                self.saturated += 1
                if e < 0.0:  # integrate only out of saturation
                    integral[j] = i
            elif u < -tm:
                u = -tm
                self.saturated += 1
                if e > 0.0:
                    integral[j] = i
            else:
                integral[j] = i
            tau[j] = u
        return tau


class SetPointRamp:
    """Joint set-points between Cartesian steps (``ArmParams.joint_ff``): a ramp over one Cartesian period.

    A new set-point q_new arriving at t_k [s] is reached along a straight line in joint space from where
    the ramp stands at t_k, q_0, over the period T [s]:

    .. math::  q^{set}(t) = q_0 + \\lambda (q_{new} - q_0), \\quad \\dot q^{set} = (q_{new} - q_0) / T
               \\text{ while } \\lambda = (t - t_k) / T < 1, \\text{ else } q_{new} \\text{ and } 0

    With the gripper law's feed-forward the set-point formed at t_k is where the reference will be at t_k + T,
    so the ramp puts the joints there on time, at the speed the path asks for, instead of one 65 Hz step
    behind it. Pure (times are handed in).
    """

    __slots__ = ("period", "q0", "q1", "t0")

    def __init__(self, period: float) -> None:
        if not period > 0:
            raise ParamError(f"SetPointRamp.period must be > 0 s, got {period}")
        self.period = float(period)
        self.q0: list[float] | None = None
        self.q1: list[float] | None = None
        self.t0 = 0.0

    def hold(self, q: Sequence[float]) -> None:
        """Stand at ``q`` [rad] from now on (no ramp: a reseed or the first command)."""
        self.q0 = self.q1 = [float(x) for x in q]

    def move(self, q_new: Sequence[float], t: float) -> None:
        """Ramp from where the set-point stands at ``t`` [s] to ``q_new`` [rad] over one period."""
        if self.q1 is None:
            self.hold(q_new)
            return
        self.q0 = self.at(t)[0]
        self.q1 = [float(x) for x in q_new]
        self.t0 = t

    def at(self, t: float) -> tuple[list[float], list[float]]:
        """(q_set [rad], dq_set [rad/s]) at time ``t`` [s]; before any set-point: ([], [])."""
        q0, q1 = self.q0, self.q1
        if q0 is None or q1 is None:
            return [], []
        lam = (t - self.t0) / self.period
        if lam >= 1.0 or q0 is q1:
            return list(q1), [0.0] * len(q1)
        lam = max(lam, 0.0)
        return ([a + lam * (b - a) for a, b in zip(q0, q1)], [(b - a) / self.period for a, b in zip(q0, q1)])
