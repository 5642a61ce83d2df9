"""InMemoryBus: slots, callbacks, per-node views, the shared receive rules and link emulation.

Claims: a view sees its own slots and only the topics it asked for; a publisher stamps seq,
clock time and the sending node; duplicates and reordered messages are dropped and counted
while a sender restart is accepted; an emulated link delivers at exactly now + delay (+ jitter
within its bounds) on the virtual clock, loses messages at its configured rate and does so
identically for one seed; the codec path refuses what the wire codec refuses, as counted drops.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest

from common.bus import REBOOT_GAP_S, RESTART_GAP_S, RESTART_WINDOW, InMemoryBus, Link, restarted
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


def test_sender_restart_is_accepted():
    _, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    pub.seq = RESTART_WINDOW + 500
    pub.put(js(1.0))
    restarted = plant.publisher(JS)  # a fresh process numbers from 1 again
    restarted.put(js(2.0))
    assert slot.count == 2 and slot.value.seq == 1 and slot.value.q[0] == 2.0
    assert not arm.drops


def test_a_late_copy_after_a_silence_is_still_old_but_a_restarted_sender_is_new():
    """The restart rule judges by stamp as well as by silence: a duplicate arriving 0.3 s late on a 2 Hz stream
    carries its old stamp and is dropped; a new process of the sender, numbering from 1, stamps later."""
    clock, hub, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    pub.seq = 40
    first = pub.put(js(1.0))
    clock.t = 0.5
    arm._deliver(JS, dataclasses.replace(first))  # the same message again, 0.5 s later
    assert slot.count == 1 and arm.drop_counts() == {f"{JS}:duplicate": 1} and not arm.restarts
    older = dataclasses.replace(first, seq=35, stamp=first.stamp - 2.5)  # one from 2.5 s before
    arm._deliver(JS, older)
    assert slot.count == 1 and arm.drop_counts()[f"{JS}:reordered"] == 1
    plant.publisher(JS).put(js(2.0))  # a restarted process: seq 1, stamped now
    assert slot.count == 2 and slot.value.seq == 1 and arm.restarts[JS] == 1


def test_without_the_silence_a_lower_seq_is_reordering_even_with_a_newer_stamp():
    clock, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    pub = plant.publisher(JS)
    pub.seq = 10
    pub.put(js(1.0))
    clock.t = RESTART_GAP_S / 2
    arm._deliver(JS, dataclasses.replace(js(2.0), seq=5, stamp=clock.t, sender="plant"))
    assert slot.count == 1 and arm.drop_counts() == {f"{JS}:reordered": 1}


def test_a_rebooted_sender_with_an_older_clock_is_accepted_after_a_long_silence():
    clock, _, plant, arm = hub_and_views()
    slot = arm.latest(JS)
    clock.t = 1000.0
    pub = plant.publisher(JS)
    pub.seq = 10
    pub.put(js(1.0))
    clock.t = 1000.0 + REBOOT_GAP_S
    arm._deliver(JS, dataclasses.replace(js(2.0), seq=1, stamp=3.0, sender="plant"))  # its clock began anew
    assert slot.count == 2 and slot.value.seq == 1 and arm.restarts[JS] == 1


@pytest.mark.parametrize("seq, stamp, silence, expected", [
    (1, 2.0, RESTART_GAP_S, True),  # silent, numbered afresh, stamped later: a new process
    (1, 1.0, RESTART_GAP_S, False),  # silent but stamped as the last one: a copy
    (1, 2.0, 0.0, False),  # not silent: reordering (a fast stream restarted is caught by the window)
    (100, 0.5, REBOOT_GAP_S, True),  # a long silence: a new process whatever its clock
])
def test_restarted_is_the_equation_of_its_docstring(seq, stamp, silence, expected):
    assert restarted(seq, 100, stamp, 1.0, silence) is expected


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
