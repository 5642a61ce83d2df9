import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from common import puma560
from common.errors import ParamError
from common.params import ArmParams, PlantParams
from sim_plant.arm import Arm

DT = 0.001
Q0 = np.array([0.2, 0.6, -0.4, 0.3, 0.5, -0.2])
Q_HANG = np.array([0.0, -1.6, -1.5, 0.0, 0.0, 0.0])  #: near the stable hanging pose (upper arm down)


def arm(q0=Q0, substeps=1, **plant):
    a = Arm(q0, PlantParams(**plant), DT, substeps)
    return a


def test_starts_braked_and_holds_under_brakes():
    a = arm()
    assert a.braked
    a.set_torque(np.zeros(6))
    for _ in range(500):
        a.step()
    np.testing.assert_array_equal(a.q, Q0)
    np.testing.assert_array_equal(a.dq, np.zeros(6))
    # brakes engaged while moving: the arm stops at once and stays
    a.release_brakes()
    for _ in range(100):
        a.step()
    q_moving = a.q.copy()
    assert np.abs(a.dq).max() > 0.01
    a.engage_brakes()
    for _ in range(500):
        a.step()
    np.testing.assert_array_equal(a.q, q_moving)
    assert not a.dq.any()


@pytest.mark.parametrize("friction", [True, False])
def test_falls_under_gravity_without_brakes(friction):
    a = arm(friction=friction)
    g = puma560.gravity(Q0)
    a.release_brakes()
    E0 = a.potential_energy()
    for _ in range(200):
        a.step()
    # joint 2 carries the weight (28 N m here, Coulomb friction 14 N m): it moves against its holding torque
    # (joint 3's 1.5 N m is below its Coulomb friction and only creeps while friction is on)
    for j in (1,) if friction else (1, 2):
        assert np.sign(a.q[j] - Q0[j]) == -np.sign(g[j])
        assert abs(a.q[j] - Q0[j]) > 0.01
    assert a.potential_energy() < E0 - 0.5


def test_holding_torque_holds():
    a = arm()
    a.release_brakes()
    a.set_torque(puma560.gravity(Q0))
    for _ in range(1000):
        a.step()
    np.testing.assert_allclose(a.q, Q0, atol=1e-9)


def _swing(substeps, seconds=6.0):
    a = arm(Q_HANG + np.array([0.0, 0.25, -0.3, 0.0, 0.3, 0.0]), substeps, friction=False)
    a.release_brakes()
    a.dq[:] = [0.0, 0.3, -0.3, 0.0, 0.5, 0.0]
    E0, E = a.energy(), []
    for k in range(int(seconds / DT)):
        a.step()
        if k % 10 == 0:
            E.append(a.energy() - E0)
    assert a.limit_hits == 0  # a free swing: the stops (which dissipate) never act
    return np.array(E), E0 - a.potential_energy() + a.kinetic_energy()


@pytest.mark.timeout(60)
def test_energy_does_not_grow_without_torque_and_friction():
    err, _ = _swing(1)
    swing = 1.0  # [J] about the swing's energy above the hanging pose (kinetic + potential)
    n = len(err) // 3
    assert np.abs(err).max() < 0.01 * swing  # symplectic Euler: a bounded O(h) oscillation...
    assert np.abs(err[-n:]).max() < 1.5 * np.abs(err[:n]).max() + 1e-4  # ...that does not drift upwards
    assert err[-n:].max() < 1e-3
    err4, _ = _swing(4)
    assert np.abs(err4).max() < 0.5 * np.abs(err).max()  # and shrinks with the step


BRIEF_GAINS = ((2500.0, 5000.0, 2500.0, 200.0, 150.0, 120.0), (150.0, 300.0, 120.0, 8.0, 6.0, 5.0))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("gains", ["brief", "ArmParams"])
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_stiff_joint_pd_is_stable_at_1ms(delay, gains):
    """Joint PD at 1 ms, friction on, torque computed from the state ``delay`` ticks old; gains:
    kp = 5000 N m/rad, kd = 300 N m s/rad on joint 2 ("brief"), or the rt_arm defaults (stiffer)."""
    if gains == "brief":
        kp, kd = (np.array(g) for g in BRIEF_GAINS)
    else:
        kp, kd = np.array(ArmParams().kp), np.array(ArmParams().kd)
    a = arm()
    a.release_brakes()
    q_ref = Q0 + 0.1
    history = [(a.q.copy(), a.dq.copy())] * (delay + 1)
    peak_late = 0.0
    for k in range(2000):
        q, dq = history[0]
        a.set_torque(kp * (q_ref - q) - kd * dq + puma560.gravity(q))
        a.step()
        history = history[1:] + [(a.q.copy(), a.dq.copy())]
        if k >= 1500:
            peak_late = max(peak_late, np.abs(a.dq).max())
    # settles: Coulomb friction (up to 27 N m) over kp leaves a small offset
    np.testing.assert_allclose(a.q, q_ref, atol=np.max(-puma560.COULOMB_NEG / kp) + 1e-3)
    assert peak_late < 1e-2  # no sustained oscillation


def test_friction_asymptotes_and_the_step_uses_it():
    a = arm()
    big = np.full(6, 10.0)  # >> coulomb_smoothing
    np.testing.assert_allclose(a.friction_torque(big.tolist()), puma560.VISCOUS * big + puma560.COULOMB_POS,
                               rtol=1e-9)
    np.testing.assert_allclose(a.friction_torque((-big).tolist()), -puma560.VISCOUS * big + puma560.COULOMB_NEG,
                               rtol=1e-9)
    assert a.friction_torque([0.0] * 6) == [0.0] * 6
    # one step's acceleration equals ABA with tau - tau_f
    a.release_brakes()
    a.dq[:] = [0.3, -0.2, 0.005, -0.004, 0.1, -1.0]
    tau = np.array([5.0, 40.0, -10.0, 1.0, -0.5, 0.2])
    a.set_torque(tau)
    q, dq = a.q.copy(), a.dq.copy()
    m = puma560.build_model()
    ddq = pin.aba(m, m.createData(), q, dq, tau - np.array(a.friction_torque(dq.tolist())))
    a.step()
    np.testing.assert_allclose(a.dq, dq + DT * ddq, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.q, q + DT * a.dq, rtol=1e-12, atol=1e-15)
    assert arm(friction=False).friction_torque(big.tolist()) == [0.0] * 6


def test_torque_is_clipped_and_bad_torque_refused():
    a = arm()
    tau_max = np.array(PlantParams().tau_max)
    assert a.set_torque(np.full(6, 1e6))
    np.testing.assert_array_equal(a.tau, tau_max)
    assert a.set_torque([-1e300] * 6)
    np.testing.assert_array_equal(a.tau, -tau_max)
    assert a.tau_clipped == 2
    a.set_torque(np.ones(6))
    for bad in (np.array([0, 0, 0, 0, 0, np.nan]), [1.0] * 5, np.ones((2, 6)), ["x"] * 6, [np.inf] * 6):
        assert not a.set_torque(bad)
    np.testing.assert_array_equal(a.tau, np.ones(6))


def test_joint_stop_holds_the_limit_and_counts_hits():
    a = arm()
    a.release_brakes()
    hi = puma560.Q_LIMITS[4, 1]
    push = puma560.gravity(Q0)
    push[4] += 15.0
    a.set_torque(push)
    for _ in range(1000):
        a.step()
        assert a.q[4] <= hi
    assert a.q[4] == hi and a.limit_hits == 1
    push[4] -= 30.0
    a.set_torque(push)
    for _ in range(200):
        a.step()
    assert a.q[4] < hi - 0.05
    push[4] += 30.0
    a.set_torque(push)
    for _ in range(1000):
        a.step()
    assert a.limit_hits == 2


@given(st.lists(st.sampled_from([-1.0, 1.0]), min_size=6, max_size=6),
       st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
@settings(max_examples=25, deadline=None)
@example(sign=[-1.0] * 6, qfrac=[-1.0, 0.75, 0.0, 0.0, 0.0, 0.0])  # joint 3's stop lifted joint 1 20 urad off its own
def test_full_torque_into_the_limits_ends_on_the_stops_at_rest(sign, qfrac):
    """Full torque (tau_max, above gravity and Coulomb friction on every joint) towards a limit, from anywhere:
    every joint reaches the stop it is driven to, enters it once (no bounce) and stays there at rest."""
    lo, hi = puma560.Q_LIMITS[:, 0], puma560.Q_LIMITS[:, 1]
    q0 = 0.5 * (lo + hi) + 0.45 * np.array(qfrac) * (hi - lo)
    a = arm(q0)
    a.release_brakes()
    a.set_torque(np.array(sign) * np.array(PlantParams().tau_max))
    for _ in range(2000):
        a.step()
    np.testing.assert_array_equal(a.q, np.where(np.array(sign) > 0, hi, lo))
    np.testing.assert_array_equal(a.dq, np.zeros(6))  # an inelastic stop, held by the torque
    assert a.limit_hits == 6 and a.numeric_faults == 0 and not a.braked


def test_bad_start_is_refused():
    with pytest.raises(ParamError, match="joint"):
        arm(np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ParamError):
        arm(np.zeros(5))
    with pytest.raises(ParamError):
        Arm(Q0, dataclasses.replace(PlantParams()), DT, substeps=0)
