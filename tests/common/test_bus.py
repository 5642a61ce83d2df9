"""InMemoryBus: slots, callbacks, per-node views, the shared receive rules and link emulation.

Claims: a view sees its own slots and only the topics it asked for; a publisher stamps seq,
clock time and the sending node; duplicates and reordered messages are dropped and counted
while a sender restart (a newer incarnation) is accepted at once and a late
copy (an older one) never is; an emulated link delivers at exactly now + delay (+ jitter
within its bounds) on the virtual clock, loses messages at its configured rate and does so
identically for one seed; the codec path refuses what the wire codec refuses, as counted drops.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest

from common.bus import INCARNATION_TIMEOUT_S, InMemoryBus, Link, judge, new_incarnation
from common.clock import VirtualClock, WallClock
from common.errors import BusError
from common.messages import CmdVel, JointState, Odom

JS = "plant/joint_state"


def js(k: float = 0.0, q5: float = 0.0) -> JointState:
    q = np.full(6, k)
    q[5] = q5
    return JointState(q=q, dq=np.zeros(6))


def hub_and_views(link: Link | None = None, codec: bool = False, links=None):
    clock = VirtualClock()
    hub = InMemoryBus(clock, link=link, codec=codec, links=links)
    return clock, hub, hub.view("plant"), hub.view("arm")


# ---------------------------------------------------------------- slots, callbacks, views

def test_slot_is_empty_until_the_first_message_then_holds_the_latest():
    clock, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    assert arm.latest(JS) is slot
    assert slot.value is None and slot.count == 0 and slot.age(clock.now()) == math.inf
    pub = plant.publisher(JS)
    clock.t = 0.5
    pub.put(js(1.0))
    clock.t = 0.75
    pub.put(js(2.0))
    assert slot.count == 2
    assert slot.value.q[0] == 2.0
    assert slot.t_rx == 0.75 and slot.age(1.0) == pytest.approx(0.25)


def test_publisher_stamps_seq_time_and_sender():
    clock, _, plant, arm = hub_and_views()
    got = []
    arm.subscribe(JS, got.append)
    pub = plant.publisher(JS)
    for t in (0.1, 0.2, 0.3):
        clock.t = t
        pub.put(js(t))
    assert [(m.seq, m.stamp, m.sender) for m in got] == [(1, 0.1, "plant"), (2, 0.2, "plant"), (3, 0.3, "plant")]


def test_every_callback_gets_every_message_and_slots_and_callbacks_coexist():
    _, _, plant, arm = hub_and_views()
    a, b = [], []
    arm.subscribe(JS, a.append)
    slot = arm.latest(JS)
    arm.subscribe(JS, b.append)
    pub = plant.publisher(JS)
    for k in range(5):
        pub.put(js(k))
    assert [m.q[0] for m in a] == [0, 1, 2, 3, 4] and [m.q[0] for m in b] == [0, 1, 2, 3, 4]
    assert slot.count == 5


def test_views_are_separate_and_only_receive_what_they_asked_for():
    clock, hub, plant, arm = hub_and_views()
    base = hub.view("base")
    arm_js = arm.latest(JS)
    base_odom = base.latest("plant/odom")
    plant.publisher(JS).put(js(1.0))
    assert arm_js.count == 1 and base_odom.count == 0
    assert base.latest(JS).count == 0  # subscribing later does not replay
    plant.publisher("plant/odom").put(Odom(1.0, 2.0, 0.5))
    assert base_odom.value.x == 1.0 and arm_js.count == 1
    # a sender does not need to subscribe to its own topic, but may
    own = plant.latest("base/cmd_vel")
    base.publisher("base/cmd_vel").put(CmdVel(0.1, 0.0))
    assert own.value.sender == "base"
    assert hub.sent[JS] == 1 and hub.sent["plant/odom"] == 1


def test_unknown_topic_is_refused():
    _, _, plant, arm = hub_and_views()
    with pytest.raises(KeyError):
        plant.publisher("plant/nothing")
    with pytest.raises(KeyError):
        arm.latest("nothing")
    with pytest.raises(KeyError):
        arm.subscribe("x/y/z", print)


# ---------------------------------------------------------------- receive rules

def test_duplicate_and_reordered_messages_are_dropped_and_counted():
    _, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    for k in range(5):
        pub.put(js(k))
    pub.seq -= 1  # the next put repeats seq 5
    pub.put(js(99))
    pub.seq -= 3  # then seq 3, older than the last accepted
    pub.put(js(98))
    assert slot.count == 5 and slot.value.q[0] == 4
    assert arm.drops[(JS, "duplicate")] == 1 and arm.drops[(JS, "reordered")] == 1
    assert arm.drop_counts() == {f"{JS}:duplicate": 1, f"{JS}:reordered": 1}
    pub.seq = 10
    pub.put(js(7))  # newer again: accepted
    assert slot.count == 6 and slot.value.seq == 11


def test_publisher_stamps_its_buses_incarnation_and_a_new_bus_has_a_newer_one():
    _, hub, plant, arm = hub_and_views()
    got = []
    arm.subscribe(JS, got.append)
    plant.publisher(JS).put(js())
    again = hub.view("plant")  # the same node made anew, as a restarted process makes its bus
    again.publisher(JS).put(js())
    assert [m.inc for m in got] == [plant.inc, again.inc] and again.inc > plant.inc
    incs = [new_incarnation() for _ in range(1000)]  # strictly increasing even within one microsecond
    assert all(b > a for a, b in zip(incs, incs[1:]))


def test_sender_restart_is_accepted_at_once_whatever_its_seq_and_stamp():
    """A restarted process (a new bus: a newer incarnation) numbers from 1 and, on another host, may stamp
    earlier than its predecessor did: its first message is accepted at once, no silence needed."""
    clock, hub, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    clock.t = 100.0
    pub = plant.publisher(JS)
    pub.seq = 5000
    pub.put(js(1.0))
    clock.t = 100.001  # no silence at all
    restarted = hub.view("plant")
    restarted.clock = VirtualClock(3.0)  # and a clock far behind (another host's, rebooted)
    restarted.publisher(JS).put(js(2.0))
    assert slot.count == 2 and slot.value.seq == 1 and slot.value.q[0] == 2.0 and slot.value.stamp == 3.0
    assert arm.restarts[JS] == 1 and not arm.drops and not arm.missed
    assert slot.restarts == 1  # what a node reads to know its sender restarted (the arm: plant_restart)


def test_a_late_copy_is_never_accepted_however_late_it_comes_or_however_it_is_stamped():
    """Same incarnation with seq <= last: a duplicate or reordered, at any delay; an older incarnation (a copy of a
    message of the process before the restart), even numbered far ahead and stamped later: old_incarnation."""
    clock, hub, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    pub.seq = 40
    first = pub.put(js(1.0))
    for delay in (0.001, 0.3, 10.0, 3600.0):
        clock.t = delay
        arm._deliver(JS, dataclasses.replace(first))  # the same message again
        arm._deliver(JS, dataclasses.replace(first, seq=35, stamp=clock.t))  # an older one, stamped now
    assert slot.count == 1 and arm.drop_counts() == {f"{JS}:duplicate": 4, f"{JS}:reordered": 4}
    new = hub.view("plant")  # the sender restarts
    new_pub = new.publisher(JS)
    for k in range(3):
        clock.t += 0.1
        new_pub.put(js(2.0))
        arm._deliver(JS, dataclasses.replace(first, seq=41 + k, stamp=clock.t + 1.0))  # old process, ahead in seq
    assert slot.count == 4 and slot.value.seq == 3 and slot.value.inc == new.inc
    assert arm.drops[(JS, "old_incarnation")] == 3 and arm.restarts[JS] == 1
    assert slot.restarts == 1  # the late copies of the old process do not count as restarts
    clock.t += INCARNATION_TIMEOUT_S / 2  # the new one silent, but not for long: still refused
    arm._deliver(JS, dataclasses.replace(first, seq=50))
    assert arm.drops[(JS, "old_incarnation")] == 4 and slot.count == 4


def test_an_incarnation_from_the_future_does_not_silence_the_real_sender_for_good():
    """A forged (or corrupted) inc far ahead is taken for a restart; once it has been silent
    INCARNATION_TIMEOUT_S the real sender's older incarnation is heard again."""
    clock, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    pub.put(js(1.0))
    arm._deliver(JS, dataclasses.replace(js(9.0), seq=1, sender="plant", inc=plant.inc + 10**12))
    assert slot.value.q[0] == 9.0
    clock.t = INCARNATION_TIMEOUT_S - 0.01
    pub.put(js(2.0))
    assert slot.value.q[0] == 9.0 and arm.drops[(JS, "old_incarnation")] == 1
    clock.t = INCARNATION_TIMEOUT_S
    pub.put(js(3.0))
    assert slot.value.q[0] == 3.0 and arm.restarts[JS] == 2 and slot.restarts == 2


@pytest.mark.parametrize("inc, seq, silence, gone, expected", [
    (7, 11, 0.0, False, "next"),
    (7, 20, 0.0, False, "next"),  # a gap: still the next accepted one
    (7, 10, 0.0, False, "duplicate"),
    (7, 10, 1e6, True, "duplicate"),  # same incarnation: silence and a lost token change nothing
    (7, 3, 1e6, True, "reordered"),
    (8, 1, 0.0, False, "restart"),  # a newer incarnation: at once, numbered afresh
    (8, 500, 0.0, False, "restart"),
    (6, 11, 0.0, False, "old_incarnation"),  # an older one: a late copy, whatever its seq
    (6, 1, INCARNATION_TIMEOUT_S - 1e-6, False, "old_incarnation"),
    (6, 1, INCARNATION_TIMEOUT_S, False, "restart"),  # the newer one went silent: it was no live process
    (6, 1, 0.0, True, "restart"),  # the token went away: an older clock's restart is let in
])
def test_judge_is_the_table_of_its_docstring(inc, seq, silence, gone, expected):
    assert judge(inc, seq, 7, 10, silence, gone) == expected


def test_sequence_numbers_are_tracked_per_sender():
    _, hub, plant, arm = hub_and_views()
    other = hub.view("plant2")
    slot = arm.latest(JS)
    plant.publisher(JS).put(js(1.0))
    other.publisher(JS).put(js(2.0))  # seq 1 as well, from another sender: not a duplicate
    assert slot.count == 2 and not arm.drops


def test_drop_warnings_are_rate_limited(caplog):
    clock, _, _, arm = hub_and_views()
    arm.warn_interval = 5.0
    with caplog.at_level(logging.WARNING, logger="remanip.bus"):
        for _ in range(10):
            arm.drop(JS, "type", "test")
        clock.t = 4.9
        arm.drop(JS, "type")
        arm.drop(JS, "length")  # another reason warns on its own
        clock.t = 5.0
        arm.drop(JS, "type")
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 3
    assert arm.drops[(JS, "type")] == 12


# ---------------------------------------------------------------- codec path

def test_codec_path_round_trips_valid_messages():
    _, _, plant, arm = hub_and_views(codec=True)
    slot = arm.latest(JS)
    sent = js(0.3, q5=-1.25)
    plant.publisher(JS).put(sent)
    assert slot.value is not sent  # a decoded copy, not the sender's object
    assert np.array_equal(slot.value.q, sent.q) and slot.value.sender == "plant"


@pytest.mark.parametrize("bad, reason", [
    (JointState(q=np.array([0, 0, math.nan, 0, 0, 0.0]), dq=np.zeros(6)), "nonfinite"),
    (JointState(q=np.zeros(5), dq=np.zeros(6)), "length"),
    (JointState(q=np.zeros(6), dq=np.full(6, math.inf)), "nonfinite"),
])
def test_codec_path_drops_invalid_messages_and_counts_them(bad, reason):
    _, _, plant, arm = hub_and_views(codec=True)
    slot = arm.latest(JS)
    got = []
    arm.subscribe(JS, got.append)
    pub = plant.publisher(JS)
    pub.put(bad)
    assert slot.value is None and not got
    assert arm.drops[(JS, reason)] == 1
    pub.put(js(1.0))  # the stream goes on
    assert slot.count == 1 and len(got) == 1


def test_without_codec_invalid_values_pass_through():
    """The in-memory shortcut does not validate: that is what ``codec=True`` is for."""
    _, _, plant, arm = hub_and_views(codec=False)
    slot = arm.latest(JS)
    plant.publisher(JS).put(JointState(q=np.zeros(5), dq=np.zeros(6)))
    assert slot.count == 1


# ---------------------------------------------------------------- link emulation

def test_delay_delivers_at_the_right_virtual_time():
    clock, _, plant, arm = hub_and_views(link=Link(delay=0.010))
    slot = arm.latest(JS)
    clock.t = 1.0
    plant.publisher(JS).put(js(1.0))
    assert slot.value is None
    clock.run_until(1.0099)
    assert slot.value is None
    clock.run_until(1.0101)
    assert slot.count == 1 and slot.t_rx == pytest.approx(1.010, abs=1e-12)
    assert slot.value.stamp == 1.0


def test_per_topic_link_overrides_the_default():
    clock, _, plant, arm = hub_and_views(link=Link(delay=0.5), links={JS: Link()})
    fast, slow = arm.latest(JS), arm.latest("plant/odom")
    plant.publisher(JS).put(js(1.0))
    plant.publisher("plant/odom").put(Odom(0.0, 0.0, 0.0))
    assert fast.count == 1 and slow.count == 0
    clock.run_until(0.5)
    assert slow.count == 1 and slow.t_rx == pytest.approx(0.5)


def _stream(link: Link, n: int, period: float = 0.001):
    """Publish ``n`` joint states every ``period`` [s]; returns (hub, arm view, arrival times, stamps)."""
    clock, hub, plant, arm = hub_and_views(link=link)
    got: list[tuple[float, float, int]] = []
    arm.subscribe(JS, lambda m: got.append((clock.now(), m.stamp, m.seq)))
    pub = plant.publisher(JS)
    for k in range(n):
        clock.call_at(k * period, lambda k=k: pub.put(js(k)))
    clock.run_until(n * period + link.delay + link.jitter + 1.0)
    return hub, arm, got


def test_loss_is_deterministic_for_a_seed_and_near_the_configured_rate():
    n, p = 4000, 0.2
    hub1, _, got1 = _stream(Link(loss=p, seed=3), n)
    hub2, _, got2 = _stream(Link(loss=p, seed=3), n)
    hub3, _, got3 = _stream(Link(loss=p, seed=4), n)
    seqs1, seqs2, seqs3 = [g[2] for g in got1], [g[2] for g in got2], [g[2] for g in got3]
    assert seqs1 == seqs2 and seqs1 != seqs3
    sigma = math.sqrt(n * p * (1 - p))
    for hub, seqs in ((hub1, seqs1), (hub3, seqs3)):
        lost = hub.lost[JS]
        assert lost + len(seqs) == n
        assert abs(lost - n * p) < 5 * sigma, (lost, n * p, sigma)



def test_receivers_count_the_seq_numbers_they_never_saw_and_senders_count_what_they_sent():
    n = 3000
    hub, arm, got = _stream(Link(loss=0.1, seed=5), n)
    lost = hub.lost[JS]
    counts = arm.link_counts()
    # a lost message in the middle of the stream is a gap; one lost at the very end is not seen as one
    assert lost - 5 <= counts[f"{JS}:missed"] <= lost and len(got) + lost == n
    assert counts[f"{JS}:received"] == len(got)
    sender = next(v for v in hub._views if v.node == "plant")
    assert sender.link_counts() == {f"{JS}:sent": n}

def test_jitter_stays_within_bounds_and_reordering_is_counted():
    delay, jitter, n = 0.004, 0.003, 2000
    hub, arm, got = _stream(Link(delay=delay, jitter=jitter, seed=1), n)
    latency = np.array([t - stamp for t, stamp, _ in got])
    assert latency.min() >= delay - 1e-12 and latency.max() <= delay + jitter + 1e-12
    assert latency.max() - latency.min() > 0.5 * jitter  # it does jitter
    reordered = arm.drops[(JS, "reordered")]
    assert reordered > 0  # jitter of 3 periods reorders some messages...
    assert len(got) + reordered == n  # ...each either delivered in order or counted
    assert [s for _, _, s in got] == sorted(s for _, _, s in got)


def test_link_emulation_is_refused_on_a_wall_clock_and_bad_links_are_refused():
    hub = InMemoryBus(WallClock(), link=Link(delay=0.01))
    plant, arm = hub.view("plant"), hub.view("arm")
    arm.latest(JS)
    with pytest.raises(BusError):
        plant.publisher(JS).put(js())
    for bad in (dict(delay=-0.1), dict(jitter=-1e-3), dict(loss=1.0), dict(loss=-0.1)):
        with pytest.raises(BusError):
            Link(**bad)
    assert Link().ideal and not Link(delay=1e-3).ideal
