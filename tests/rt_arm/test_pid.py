import collections

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.bus import InMemoryBus
from common.clock import VirtualClock
from common.errors import ParamError
from common.messages import JointState, JointTorque
from common.node import Node, run_virtual
from common.params import TORQUE_AGE_LIMIT_S, ArmParams, PlantParams, Rates, Safety
from common.paths import Line
from common.scenario import Scenario
from rt_arm import ik
from rt_arm.pid import JointPID
from sim_plant.arm import Arm
from sim_plant.node import PlantNode

TAU_MAX = PlantParams().tau_max
finite = st.floats(-10, 10)
vec6 = st.lists(finite, min_size=6, max_size=6)


def _pid(**kw):
    a = dict(kp=[100.0] * 6, ki=[50.0] * 6, kd=[10.0] * 6, i_max=[5.0] * 6, tau_max=TAU_MAX, dt=0.001)
    a.update(kw)
    return JointPID(**a)


# ---------------------------------------------------------------- the law

def test_proportional_and_derivative_on_measurement():
    pid = _pid(ki=[0.0] * 6)
    q = [0.1, -0.2, 0.3, 0.0, 0.0, 0.0]
    tau = pid.step([0.0] * 6, q, [0.0] * 6)
    np.testing.assert_allclose(tau, [-100 * x for x in q])
    # a set-point jump changes only the P term: no derivative kick
    pid2 = _pid(ki=[0.0] * 6, kd=[1e6] * 6)
    assert pid2.step([0.01] * 6, [0.0] * 6, [0.0] * 6) == pytest.approx([1.0] * 6)
    # the D term acts on the measured velocity
    assert pid.step([0.0] * 6, [0.0] * 6, [0.5] * 6) == pytest.approx([-5.0] * 6)


def test_integral_accumulates_and_is_clamped():
    pid = _pid(kp=[0.0] * 6, kd=[0.0] * 6)
    e = [0.01, -0.01, 0.0, 0.02, 0.0, 0.0]
    tau = pid.step(e, [0.0] * 6, [0.0] * 6)
    np.testing.assert_allclose(tau, [50.0 * x * 0.001 for x in e])
    for _ in range(15_000):
        tau = pid.step(e, [0.0] * 6, [0.0] * 6)
    np.testing.assert_allclose(tau, [5.0, -5.0, 0.0, 5.0, 0.0, 0.0])
    pid.reset()
    assert pid.integral == [0.0] * 6


def test_no_integration_into_saturation_and_frozen_integral():
    pid = _pid(kp=[1e5] * 6, i_max=[1e9] * 6)
    for _ in range(1000):
        tau = pid.step([1.0] * 6, [0.0] * 6, [0.0] * 6)
    assert tau == pytest.approx(list(TAU_MAX))
    assert pid.integral == [0.0] * 6  # saturated and pushing further: no wind-up
    assert pid.saturated == 6000
    # out of saturation it integrates again
    pid.step([1e-4] * 6, [0.0] * 6, [0.0] * 6)
    assert all(i > 0 for i in pid.integral)
    frozen = list(pid.integral)
    pid.step([1e-4] * 6, [0.0] * 6, [0.0] * 6, integrate=False)
    assert pid.integral == frozen


@given(q_set=vec6, q=vec6, dq=vec6, ff=vec6)
def test_output_never_exceeds_the_actuator_limit(q_set, q, dq, ff):
    pid = _pid(kp=[1e4] * 6, kd=[1e3] * 6)
    for _ in range(3):
        tau = pid.step(q_set, q, dq, ff)
    assert all(abs(t) <= m for t, m in zip(tau, TAU_MAX))


def test_bad_gains_are_refused():
    with pytest.raises(ParamError, match="ki"):
        _pid(ki=[1.0] * 5)
    with pytest.raises(ParamError, match="dt"):
        _pid(dt=0.0)
    with pytest.raises(ParamError, match="tau_max"):
        _pid(tau_max=[0.0] * 6)


# ---------------------------------------------------------------- step response on the real plant

class StepDriver(Node):
    """The default-gain PID answering each joint_state, with a set-point step at t_step."""

    name = "arm"

    def __init__(self, clock, bus, q0, dq_step, t_step):
        super().__init__(clock, bus)
        arm, plant = ArmParams(), PlantParams()
        self.pid = JointPID.from_params(arm, plant, 1000.0)
        self.q0, self.dq_step, self.t_step = list(q0), list(dq_step), t_step
        self.pub = self.publisher("arm/joint_torque")
        self.log: list[tuple[float, list[float]]] = []
        self.on_message("plant/joint_state", self.on_js)

    def on_js(self, msg: JointState) -> None:
        t = self.clock.now()
        q_set = [a + b for a, b in zip(self.q0, self.dq_step)] if t >= self.t_step else self.q0
        tau = self.pid.step(q_set, msg.q.tolist(), msg.dq.tolist())
        self.pub.put(JointTorque(tau=np.array(tau), js_seq=msg.seq))
        self.log.append((t, msg.q.tolist()))


def _step_response(q0, dq_step, t_step=0.3, t_end=0.75):
    sc = Scenario(name="step", path=Line((0.5, -0.2, 0.0), (0.5, 0.2, 0.0)))
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    plant = PlantNode(clock, hub.view("plant"), sc, np.array(q0))
    drv = StepDriver(clock, hub.view("arm"), q0, dq_step, t_step)
    run_virtual(clock, [plant, drv], t_end)
    t = np.array([x[0] for x in drv.log])
    q = np.array([x[1] for x in drv.log])
    return t - t_step, q, plant


def _settling(t, y, band):
    """Settling time [s] of the normalised response y (target 1) into +-band, and its overshoot."""
    after = t >= 0
    outside = np.nonzero(np.abs(y[after] - 1.0) > band)[0]
    ts = t[after][outside[-1]] if len(outside) else 0.0
    return float(ts), float(max(0.0, y[after].max() - 1.0))


POSES = {"home": ik.Q_HOME, "up_left": ik.nearest_position(np.array([0.45, 0.3, 0.25]), ik.Q_HOME)}


@pytest.mark.timeout(120)
@pytest.mark.parametrize("pose", list(POSES))
@pytest.mark.parametrize("sign", [1, -1])
def test_a_tenth_of_a_radian_step_settles_in_0_3_s_without_10_percent_overshoot(pose, sign):
    q0 = POSES[pose]
    for j in range(6):
        h = 0.1 * sign
        dq = [0.0] * 6
        dq[j] = h
        t, q, plant = _step_response(q0, dq)
        y = (q[:, j] - q0[j]) / h
        ts, overshoot = _settling(t, y, band=0.02)
        assert ts <= 0.3, f"joint {j + 1} ({pose}, {sign:+d}): settles (2 %) in {ts:.3f} s"
        assert overshoot < 0.10, f"joint {j + 1} ({pose}, {sign:+d}): overshoot {overshoot:.1%}"
        # the other joints hold (coupling and gravity are rejected)
        others = np.delete(np.abs(q - q0), j, axis=1)
        assert others[t > 0.3].max() < 0.005
        assert plant.world.watchdog_trips == 0


@pytest.mark.timeout(60)
def test_all_joints_stepping_at_once_settle_too():
    q0 = POSES["home"]
    dq = [0.1, -0.1, 0.1, -0.1, 0.1, -0.1]
    t, q, _ = _step_response(q0, dq)
    for j in range(6):
        ts, overshoot = _settling(t, (q[:, j] - q0[j]) / dq[j], band=0.02)
        assert ts <= 0.3 and overshoot < 0.10, f"joint {j + 1}: {ts:.3f} s, {overshoot:.1%}"


# ---------------------------------------------------------------- set-point ramp and velocity feed-forward

def test_ramp_reaches_the_new_set_point_in_one_period_at_constant_speed():
    from rt_arm.pid import SetPointRamp

    r = SetPointRamp(0.02)
    assert r.at(0.0) == ([], [])
    r.move([0.0, 1.0], 0.0)  # the first set-point: held, no ramp
    assert r.at(0.005) == ([0.0, 1.0], [0.0, 0.0])
    r.move([0.2, 0.8], 1.0)
    q, dq = r.at(1.005)
    assert q == pytest.approx([0.05, 0.95]) and dq == pytest.approx([10.0, -10.0])
    assert r.at(1.02) == ([0.2, 0.8], [0.0, 0.0])
    r.move([0.4, 0.8], 1.03)
    r.move([0.0, 0.0], 1.04)  # early: from where the ramp stands (halfway), no jump
    assert r.at(1.04)[0] == pytest.approx([0.3, 0.8])
    r.hold([5.0, 5.0])
    assert r.at(1.041) == ([5.0, 5.0], [0.0, 0.0])


def test_velocity_feedforward_cancels_the_derivative_drag_and_none_is_the_paper_pid():
    pid_a = JointPID([100.0], [0.0], [10.0], [1.0], [1e3], 0.001)
    pid_b = JointPID([100.0], [0.0], [10.0], [1.0], [1e3], 0.001)
    # a joint moving with its set-point at 2 rad/s: without dq_set, kd drags it (-20 N m); with it, nothing
    assert pid_a.step([1.0], [1.0], [2.0]) == pytest.approx([-20.0])
    assert pid_b.step([1.0], [1.0], [2.0], dq_set=[2.0]) == pytest.approx([0.0])
    assert JointPID([100.0], [5.0], [10.0], [1.0], [1e3], 0.001).step([0.3], [0.1], [0.7]) == \
        JointPID([100.0], [5.0], [10.0], [1.0], [1e3], 0.001).step([0.3], [0.1], [0.7], dq_set=None)


# ---------------------------------------------------------------- the delay margin, and K (docs/safety.md)

def _delayed_loop(delay: int, step: float = 0.02, t_end: float = 2.0) -> np.ndarray:
    """The plant's arm under the PID, each torque applied ``delay`` plant ticks after the state it answers (0: in the
    tick of that state, the in-process loop), after a ``step`` [rad] of every set-point from rest at home; the
    largest |error| [rad] per joint over the last 0.5 s."""
    pp, ap = PlantParams(), ArmParams()
    arm = Arm(np.array(ik.Q_HOME), pp, 0.001)
    arm.release_brakes()
    pid = JointPID.from_params(ap, pp, 1000.0)
    q_set = list(ik.Q_HOME)
    for _ in range(1500):  # settled under gravity, no delay
        arm.set_torque(np.array(pid.step(q_set, arm.q.tolist(), arm.dq.tolist())))
        arm.step()
    q_set = [x + step for x in q_set]
    held = collections.deque([arm.tau] * delay)
    n = round(t_end / 0.001)
    err = np.zeros((n, 6))
    for k in range(n):
        held.append(np.array(pid.step(q_set, arm.q.tolist(), arm.dq.tolist())))
        arm.set_torque(held.popleft())
        arm.step()
        err[k] = np.abs(np.array(q_set) - arm.q)
    return err[-500:].max(axis=0)


@pytest.mark.timeout(60)
def test_the_delay_margin_is_8_to_9_ticks_and_K_is_at_most_half_of_it():
    """The PID's delay margin on the plant's arm, measured: with 8 ticks (8 ms) between a state and the torque
    answering it the loop settles; with 9 it keeps oscillating (a limit cycle held by the torque limits). K, the
    oldest state a torque may answer, is half the margin or less, and at most 5 ms. A retune that moves the margin
    fails here: derive K again (common/params.py, docs/safety.md)."""
    assert _delayed_loop(8).max() < 1e-4  # settled
    assert _delayed_loop(9).max() > 1e-3  # still oscillating after 1.5 s
    s = Safety()
    K = s.torque_age_ticks(Rates().plant_hz)
    assert 2 * K <= 8 and K * 0.001 <= TORQUE_AGE_LIMIT_S
    with pytest.raises(ParamError, match="torque_age_max_s"):
        Safety(torque_age_max_s=0.006)


def test_reset_can_start_the_integral_at_a_holding_torque():
    """JointPID.reset(hold): a bumpless start (the arm on a restarted plant): on a zero error the first torque is
    ``hold``, clamped to i_max; reset() clears it."""
    pid = _pid(kp=[100.0] * 6, kd=[1.0] * 6)
    hold = [0.0, 3.0, -1.0, 0.5, 9.0, -9.0]
    pid.reset(hold=hold)
    tau = pid.step([0.2] * 6, [0.2] * 6, [0.0] * 6)
    np.testing.assert_allclose(tau, [0.0, 3.0, -1.0, 0.5, 5.0, -5.0])  # i_max = 5 N m
    pid.reset()
    assert pid.integral == [0.0] * 6
    with pytest.raises(ParamError, match="6 values"):
        pid.reset(hold=[1.0])
