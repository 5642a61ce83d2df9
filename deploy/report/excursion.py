"""The gripper's excursion: how far the true gripper strays from the arm's reference, and how far it may.

The measure (:func:`excursion`): over a window, the largest ``||r_g,true - r_dg||`` and, apart, its largest z part
``|z_g,true - z_dg|``, with ``r_g,true`` from ground truth (``plant/truth``) and ``r_dg`` the gripper reference the
arm commands (``arm/gripper_ref``). Each truth sample is paired (:func:`pair`) with the newest reference computed
from a joint state no later than it (``GripperRef.t_plant`` against ``Truth``'s stamp: both the plant process's
clock, the telemetry bridge's rule), and only with a reference of the same plant process: a restarted plant starts
again at the scenario's start pose, a new world, not a fling.

The bound (:func:`bound`), from the parameters (docs/method.md, docs/design.md "Safety behaviour"):

    E_max   = e_ss + v_0 (T_h + tau_b) + v_0^2 / (2 a_max) + (v_ref + V_max) T_w
    E_z,max = e_ss,z + DZ,   DZ = 0.02 m

- ``e_ss`` [m]: the steady error, the largest ``||r_g,true - r_dg||`` while nothing is wrong (a fault row: the
  second before the injection; the soak: the median of its window); ``e_ss,z`` its z part.
- ``v_0 (T_h + tau_b) + v_0^2 / (2 a_max)``: the base's travel while the arm cannot follow the reference (it holds
  its joints, C = 0, or its brakes are on): the base keeps its last command, at most ``v_0`` (its speed when the
  trouble starts), for at most ``T_h = max(stale, frozen, base_timeout) + SLACK_S``: the base node commands zero
  once an input is older than its threshold, seen at its next step (``max(ref_stale_s, scan_stale_s,
  odom_stale_s)`` + one base period), or once the odometry has stood still ``odom_frozen_s`` while it moves (+ an
  odometry and a base period), and the plant brings a base it no longer hears to rest after
  ``base_cmd_timeout_periods`` base periods, plant time; ``SLACK_S``, the allowance every fault deadline takes for
  this machine's stalls. Then it stops under the acceleration limit ``a_max`` (``base_accel_max``) behind the
  first-order lag ``tau_b`` (``base_lag_s``: ``v_0 tau_b`` more).
- ``(v_ref + V_max) T_w``: braking: a stalled torque stream is braked after ``T_w = torque_timeout_s`` of plant
  ticks; until then the gripper goes on at most at its own speed against the base (the reference's ``v_ref`` plus
  the base's ``V_max``). Brakes hold the joints at once (sim_plant.arm): then the gripper goes with the base (the
  term above).
- The base never moves in z, so the z part gets only the steady z error and ``DZ``.

Pure functions on plain series: the fault rows (:mod:`deploy.faults.check`) and the soak (:mod:`deploy.soak.runner`)
feed them what their probes received.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

from deploy.report.progress import E_MAX_M

DZ = 0.02  #: [m] the z part may exceed the steady z error by this much
BEFORE_S = 1.0  #: [s] the window starts this long before the fault
AFTER_S = 2.0  #: [s] and ends this long after the recovery
#: [s] a reference belongs to a plant process whose first truth was stamped at most this much after the joint
#: state the reference was computed from (the plant publishes its first joint state and truth within a tick or two)
FIRST_TRUTH_SLACK_S = 0.1
#: [m] a gripper farther than this from its reference before the fault is not steady: no bound can be derived from
#: it (the progress check's bound on the true gripper error)
STEADY_MAX = E_MAX_M


@dataclass(frozen=True)
class Bound:
    """The bound's terms [m] (:func:`bound`); ``total`` and ``z`` are the limits."""

    steady: float
    steady_z: float
    travel: float
    brake: float

    @property
    def total(self) -> float:
        """E_max = e_ss + travel + brake."""
        return self.steady + self.travel + self.brake

    @property
    def z(self) -> float:
        """E_z,max = e_ss,z + DZ."""
        return self.steady_z + DZ

    def formula(self) -> str:
        return (f"{self.total:.3f} m = steady {self.steady:.3f} + base travel {self.travel:.3f} + braking "
                f"{self.brake:.3f}; z {self.z:.3f} m = steady z {self.steady_z:.3f} + {DZ:g}")


#: [s] allowance on every deadline: observation resolution and this machine's stalls (the fault rows' deadlines
#: take it too, deploy.faults.check)
SLACK_S = 0.3


def hold_time(params) -> float:
    """T_h [s] = max(max(ref_stale_s, scan_stale_s, odom_stale_s) + 1 / base_hz, odom_frozen_s + 1 / odom_hz +
    1 / base_hz, base_cmd_timeout_periods / base_hz) + SLACK_S: the longest the base keeps a command while the arm
    cannot follow (an input gone stale, odometry frozen while the base moves, the base silent), on a machine that
    may hold a process up by SLACK_S."""
    s, base_period = params.safety, 1.0 / params.rates.base_hz
    stale = max(s.ref_stale_s, s.scan_stale_s, s.odom_stale_s) + base_period
    frozen = s.odom_frozen_s + 1.0 / params.rates.odom_hz + base_period
    return max(stale, frozen, s.base_cmd_timeout_periods * base_period) + SLACK_S


def bound(params, steady: float, steady_z: float, v0: float) -> Bound:
    """E_max = e_ss + v_0 (T_h + tau_b) + v_0^2 / (2 a_max) + (v_ref + V_max) T_w; E_z,max = e_ss,z + DZ
    (module docstring). ``params``: common.params.Params; ``v0`` [m/s]: the base's speed bound, at most V_max."""
    p = params
    v = min(max(v0, 0.0), p.paper.V_max)
    travel = v * (hold_time(p) + p.plant.base_lag_s) + v * v / (2.0 * p.plant.base_accel_max)
    brake = (p.paper.v_ref + p.paper.V_max) * p.safety.torque_timeout_s
    return Bound(steady, steady_z, travel, brake)


@dataclass(frozen=True)
class Sample:
    """One truth sample paired with its reference: ``t`` [s] when it was sent, the error ``e`` and its z part [m]."""

    t: float
    e: float
    e_z: float


def pair(truth: Sequence[tuple[float, float, int, Sequence[float]]],
         refs: Sequence[tuple[float, Sequence[float]]], first: dict[int, float] | None = None) -> list[Sample]:
    """Truth samples ``(t_sent, stamp, plant incarnation, r_g)`` (in order) paired with references ``(t_plant,
    r_dg)``: the newest reference whose ``t_plant`` is at most the truth's stamp and not older than the first truth
    of that plant process (less ``FIRST_TRUTH_SLACK_S``). A truth sample without one is left out. ``first``
    (incarnation -> stamp of its first truth) is kept across calls by a caller that pairs a stream in pieces."""
    order = sorted(range(len(refs)), key=lambda i: refs[i][0])
    tps = [refs[i][0] for i in order]
    first = {} if first is None else first
    out = []
    for t, stamp, inc, rg in truth:
        first.setdefault(inc, stamp)
        k = bisect_right(tps, stamp) - 1
        if k < 0 or tps[k] < first[inc] - FIRST_TRUTH_SLACK_S:
            continue
        rdg = refs[order[k]][1]
        d = [a - b for a, b in zip(rg, rdg)]
        out.append(Sample(t, math.sqrt(sum(x * x for x in d)), abs(d[2])))
    return out


@dataclass(frozen=True)
class Excursion:
    """The largest error [m] in a window, its largest z part, when the largest came [s], and the samples it saw."""

    e: float
    e_z: float
    t_max: float
    n: int

    def within(self, b: Bound) -> bool:
        return self.e <= b.total and self.e_z <= b.z


def excursion(samples: Sequence[Sample], t_from: float, t_to: float) -> Excursion | None:
    """max ||r_g,true - r_dg|| and max |z part| over the samples sent in [t_from, t_to]; None without one."""
    win = [s for s in samples if t_from <= s.t <= t_to]
    if not win:
        return None
    top = max(win, key=lambda s: s.e)
    return Excursion(top.e, max(s.e_z for s in win), top.t, len(win))


def steady(samples: Sequence[Sample], t_from: float, t_to: float) -> tuple[float, float] | None:
    """The steady error before a fault: (largest error, largest z part) over [t_from, t_to]; None without a sample."""
    x = excursion(samples, t_from, t_to)
    return None if x is None else (x.e, x.e_z)


def median(xs: Sequence[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return (s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])) if n else math.nan
