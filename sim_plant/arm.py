"""The Puma 560 arm of the plant: forward dynamics, friction, torque limits, joint stops, brakes.

One plant tick of ``dt`` [s] runs ``substeps`` semi-implicit (symplectic) Euler steps of h = dt / substeps:

.. math:: \\ddot q = \\mathrm{ABA}(q, \\dot q, \\tau_{sat} - \\tau_f(\\dot q)),\\quad
          \\dot q \\mathrel{+}= h\\,\\ddot q,\\quad q \\mathrel{+}= h\\,\\dot q

with the armature J_m G^2 inside the model's mass matrix (``common.puma560``), the torque command
clipped to +- tau_max [N m] when it arrives, and joint-side friction

.. math:: \\tau_f = B\\,\\dot q + a\\,s + b\\,|s|,\\quad s = \\tanh(\\dot q / \\epsilon),\\quad
          a = (C^+ - C^-)/2,\\; b = (C^+ + C^-)/2

(so tau_f -> C^+ for dq >> eps and C^- for dq << -eps; eps = ``coulomb_smoothing`` [rad/s]).
Joint limits are inelastic stops: a joint that crosses its limit is put back on it and its
outward velocity is zeroed (entering a stop counts one limit hit). Brakes hold the arm: while
engaged the velocity is zero and the position fixed.

The step is written for speed (it runs 1000 times per simulated second): Python floats for the
per-joint friction and stop logic, preallocated arrays for Pinocchio, no per-step allocation
beyond a few small temporaries.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from common import puma560
from common.errors import ParamError
from common.params import PlantParams

#: [rad] a joint leaves its stop once this far inside the limit: a new entry after less is not a new hit (the
#: reaction of another joint's inelastic stop lifts a held joint some 20 urad off its own, then it settles back)
STOP_RELEASE = 1e-3
_F64 = np.dtype(np.float64)  #: (``dtype is _F64`` is ~2x cheaper than ``dtype == np.float64``)


class Arm:
    """State q [rad], dq [rad/s] (arrays owned and updated in place), torque command tau [N m]."""

    def __init__(self, q0: np.ndarray, params: PlantParams, dt: float, substeps: int = 1,
                 model: pin.Model | None = None) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise ParamError(f"Arm: q0 must be 6 finite joint angles [rad], got {q0!r}")
        lo, hi = puma560.Q_LIMITS[:, 0], puma560.Q_LIMITS[:, 1]
        if np.any(q0 < lo) or np.any(q0 > hi):
            bad = [i + 1 for i in range(6) if not lo[i] <= q0[i] <= hi[i]]
            raise ParamError(f"Arm: q0 is outside the joint limits at joint(s) {bad}: {np.degrees(q0).round(1)} deg")
        if not (dt > 0 and int(substeps) == substeps and substeps >= 1):
            raise ParamError(f"Arm: need dt > 0 and an integer substeps >= 1, got {dt}, {substeps}")
        self.model = model if model is not None else puma560.build_model()
        self.data = self.model.createData()
        self.params = params
        self.dt, self.substeps, self.h = float(dt), int(substeps), float(dt) / int(substeps)
        self.q = q0.copy()
        self.dq = np.zeros(6)
        self._tau_max = [float(x) for x in params.tau_max]
        self.friction = bool(params.friction)
        self._lo, self._hi = lo.tolist(), hi.tolist()
        self._B = puma560.VISCOUS.tolist()
        self._a = (0.5 * (puma560.COULOMB_POS - puma560.COULOMB_NEG)).tolist()
        self._b = (0.5 * (puma560.COULOMB_POS + puma560.COULOMB_NEG)).tolist()
        self._inv_eps = 1.0 / params.coulomb_smoothing
        self._tau_net = np.zeros(6)
        self._at_limit = [False] * 6
        self.braked = True  #: brakes engaged (the plant starts braked)
        self.limit_hits = 0  #: joint-stop entries since start
        self.tau_clipped = 0  #: torque commands with at least one joint above tau_max
        self.numeric_faults = 0  #: non-finite states caught (the arm is then braked at its last good pose)
        self._tau_list = [0.0] * 6  #: [N m] latest command, already clipped (see :attr:`tau`)

    # ---- commands
    def set_torque(self, tau: np.ndarray | list[float]) -> bool:
        """Store a torque command [N m], clipped to +- tau_max; False (and ignored) if not 6 finite numbers."""
        if type(tau) is np.ndarray and tau.dtype is _F64 and tau.shape == (6,):
            tl = tau.tolist()
        else:
            try:
                tl = [float(x) for x in np.asarray(tau, dtype=float).ravel().tolist()]
            except (TypeError, ValueError):
                return False
            if len(tl) != 6:
                return False
        if not math.isfinite(sum(tl)) and not all(map(math.isfinite, tl)):  # (a huge finite sum may overflow)
            return False
        m = self._tau_max
        for x, x_max in zip(tl, m):
            if x > x_max or x < -x_max:
                self.tau_clipped += 1
                tl = [min(max(x, -m[i]), m[i]) for i, x in enumerate(tl)]
                break
        self._tau_list = tl
        return True

    @property
    def tau(self) -> np.ndarray:
        """[N m] the latest torque command, already clipped (a copy)."""
        return np.array(self._tau_list)

    def engage_brakes(self) -> None:
        """Hold the arm where it is: velocity zero, position fixed."""
        self.braked = True
        self.dq[:] = 0.0

    def release_brakes(self) -> None:
        self.braked = False

    # ---- dynamics
    def friction_torque(self, dq: list[float]) -> list[float]:
        """Joint-side friction tau_f(dq) [N m] (module docstring), zero when friction is off."""
        if not self.friction:
            return [0.0] * 6
        k, B, a, b, tanh = self._inv_eps, self._B, self._a, self._b, math.tanh
        out = []
        for i in range(6):
            x = dq[i]
            s = tanh(x * k)
            out.append(B[i] * x + a[i] * s + b[i] * abs(s))
        return out

    def step(self) -> None:
        """Advance one plant tick (``substeps`` symplectic Euler steps); nothing moves while braked."""
        if self.braked:
            return
        for _ in range(self.substeps):
            if not self._substep():
                return

    def _substep(self) -> bool:
        """One symplectic Euler step of h, friction and stops fused in one per-joint loop (the same
        formulas as :meth:`friction_torque` and the module docstring); False after a numeric fault."""
        h, lo, hi, at = self.h, self._lo, self._hi, self._at_limit
        ql, dql, tau = self.q.tolist(), self.dq.tolist(), self._tau_list
        if self.friction:
            k, B, a, b, tanh, tn = self._inv_eps, self._B, self._a, self._b, math.tanh, self._tau_net
            net = []
            for i in range(6):
                x = dql[i]
                s = tanh(x * k)
                net.append(tau[i] - B[i] * x - a[i] * s - b[i] * abs(s))
            tn[...] = net  # ([...] = is a third cheaper than [:] = for a list into a 6-array)
        else:
            tn = self._tau_net
            tn[...] = tau
        ddq = pin.aba(self.model, self.data, self.q, self.dq, tn).tolist()
        q_new, dq_new = [], []
        for i in range(6):
            v = dql[i] + h * ddq[i]
            x = ql[i] + h * v
            if x > hi[i]:
                x = hi[i]
                if v > 0.0:
                    v = 0.0
            elif x < lo[i]:
                x = lo[i]
                if v < 0.0:
                    v = 0.0
            else:
                if at[i] and lo[i] + STOP_RELEASE < x < hi[i] - STOP_RELEASE:
                    at[i] = False
                q_new.append(x)
                dq_new.append(v)
                continue
            if not at[i]:
                at[i] = True
                self.limit_hits += 1
            q_new.append(x)
            dq_new.append(v)
        if not math.isfinite(sum(q_new) + sum(dq_new)):
            self._numeric_fault()
            return False
        self.q[...] = q_new
        self.dq[...] = dq_new
        return True

    def _numeric_fault(self) -> None:
        """The integrator produced a non-finite state: restore the last good pose, brake, count."""
        self.numeric_faults += 1
        self.q[:] = np.clip(self.q, self._lo, self._hi)  # the pose before the failed step
        self.dq[:] = 0.0
        self.braked = True

    # ---- observers
    def kinetic_energy(self) -> float:
        """0.5 dq^T M(q) dq [J], M including the armature."""
        M = pin.crba(self.model, self.data, self.q)
        M = np.triu(M) + np.triu(M, 1).T
        return float(0.5 * self.dq @ M @ self.dq)

    def potential_energy(self) -> float:
        """Gravitational potential energy [J] (zero at shoulder height)."""
        return float(pin.computePotentialEnergy(self.model, self.data, self.q))

    def energy(self) -> float:
        """Total mechanical energy [J]."""
        return self.kinetic_energy() + self.potential_energy()
