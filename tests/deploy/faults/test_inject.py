"""What the fault tool injects (deploy/faults/inject.py) and how it reads what it observes (deploy/faults/probe.py,
deploy/faults/check.py, deploy/faults/registry.py): no processes, the real codec and the real matrix."""

from __future__ import annotations

import math
import random

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import MessageError
from common.messages import MAX_PAYLOAD, TOPICS, Odom, decode, encode, message_type
from common.scenario import load
from deploy.faults.check import Deadlines, Row, sent_times
from deploy.faults.inject import BAD_KINDS, OUT_OF_RANGE, SENDER, bad_payload, forged, out_of_range, template
from deploy.faults.registry import write_scenario
from deploy.faults.runner import FAULTS, LAYOUTS, matrix, select
from deploy.faults.timeline import Timeline
from deploy.scenarios import resolve

ALL_TOPICS = [*TOPICS, "plant/health", "telemetry/health"]


def _reason(topic: str, data: bytes) -> str | None:
    try:
        decode(message_type(topic), data)
    except MessageError as e:
        return e.reason
    return None


@pytest.mark.parametrize("topic", ALL_TOPICS)
@pytest.mark.parametrize("kind", list(BAD_KINDS))
def test_every_bad_payload_is_refused_for_the_reason_it_promises(topic, kind):
    rng = random.Random(f"{topic}/{kind}")
    for _ in range(20):
        data = bad_payload(topic, kind, rng)
        got = _reason(topic, data)
        assert got is not None, f"{kind} on {topic} decoded as a valid message"
        if BAD_KINDS[kind] is not None:
            assert got == BAD_KINDS[kind], f"{kind} on {topic}: refused as {got}, promised {BAD_KINDS[kind]}"
    if kind == "oversized":
        assert len(data) == MAX_PAYLOAD + 1


@pytest.mark.parametrize("topic", ALL_TOPICS)
def test_templates_are_valid_messages_of_their_topic(topic):
    msg = template(message_type(topic))
    again = decode(message_type(topic), encode(msg))
    assert type(again) is message_type(topic) and again.sender == SENDER


@pytest.mark.parametrize("topic", list(OUT_OF_RANGE))
def test_out_of_range_values_are_valid_messages_carrying_the_absurd_values(topic):
    msg = decode(message_type(topic), out_of_range(topic, seq=7))
    assert msg.seq == 7 and msg.sender == SENDER
    for field, value in OUT_OF_RANGE[topic][0].items():
        got = getattr(msg, field)
        assert (got.tolist() if hasattr(got, "tolist") else got) == value


def test_an_out_of_range_torque_answering_the_newest_joint_state_is_clipped_one_answering_none_is_refused_as_stale():
    """The plant judges a torque's age (the joint state it answers, K ticks) before its values: the injected 1e6 N m
    answers the newest joint state, so the row sees its clipping (tau_clipped); without a state to answer (js_seq 0,
    as the row sent it before the plant judged ages) it is refused as stale and its values are never looked at."""
    from common.bus import InMemoryBus
    from common.clock import VirtualClock
    from deploy.factory import make_node

    clock = VirtualClock()
    hub = InMemoryBus(clock)
    plant = make_node("plant", clock, hub.view("plant"), resolve("paper"))
    plant.start()
    for _ in range(20):
        plant.step()
    probe = hub.view("probe").publisher("arm/joint_torque")
    c0 = plant.health().counters
    probe.put(decode(message_type("arm/joint_torque"), out_of_range("arm/joint_torque", seq=1)))
    c1 = plant.health().counters
    assert c1["torque_stale"] == c0["torque_stale"] + 1 and c1["tau_clipped"] == c0["tau_clipped"]
    fresh = out_of_range("arm/joint_torque", seq=2, answers=plant._js_pub.seq)
    probe.put(decode(message_type("arm/joint_torque"), fresh))
    c2 = plant.health().counters
    assert c2["tau_clipped"] == c1["tau_clipped"] + 1 and c2["torque_stale"] == c1["torque_stale"]
    with pytest.raises(ValueError, match="answers no message"):
        out_of_range("base/cmd_vel", answers=3)


@settings(max_examples=60, deadline=None)
@given(seq=st.integers(0, 1 << 40), stamp=st.floats(-1e6, 1e6), x=st.floats(-100, 100),
       sender=st.text(min_size=1, max_size=10), inc=st.integers(0, 1 << 62))
def test_a_forged_message_changes_exactly_what_was_asked(seq, stamp, x, sender, inc):
    base = Odom(1.0, 2.0, 0.5, 0.1, 0.0, 0.0)
    base.seq, base.stamp, base.sender, base.inc = 3, 9.0, "plant", 77
    m = decode(Odom, forged(base, seq=seq, stamp=stamp, sender=sender, fields={"x": x}, inc=inc))
    assert (m.seq, m.stamp, m.sender, m.inc, m.x) == (seq, stamp, sender, inc, x)
    assert (m.y, m.theta, m.vx) == (2.0, 0.5, 0.1)
    same = decode(Odom, forged(base))
    assert (same.seq, same.stamp, same.sender, same.inc, same.x) == (3, 9.0, "plant", 77, 1.0)


def test_nonfinite_payloads_really_carry_nan_or_inf():
    rng = random.Random(1)
    for topic in ("plant/odom", "plant/joint_state", "arm/health"):
        d = msgpack.unpackb(bad_payload(topic, "nonfinite", rng), raw=False)
        numbers = [v for v in _flatten(d) if isinstance(v, float)]
        assert any(not math.isfinite(v) for v in numbers), topic


def _flatten(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _flatten(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _flatten(v)
    else:
        yield obj


def test_event_time_takes_the_senders_clock_offset_per_incarnation():
    """A record received late (a busy observer) is placed at its send time; a restarted sender (a new incarnation)
    stamps on the same host clock, but its messages take their own way (latency 2 ms, not 1 ms): its own offset."""
    tl = Timeline()
    for k in range(50):  # sender clock = probe clock - 100 s; latency 1 ms, one record received 0.4 s late
        late = 0.4 if k == 20 else 0.0
        tl.add({"k": "truth", "t": 100.0 + 0.1 * k + 0.001 + late, "st": 0.1 * k, "snd": "plant", "inc": 1})
    for k in range(30):  # the same sender restarted at probe time 106: the same clock, a new incarnation
        tl.add({"k": "truth", "t": 106.0 + 0.1 * k + 0.002, "st": 6.0 + 0.1 * k, "snd": "plant", "inc": 2})
    late = tl.get("truth", since=102.3, until=102.5)[0]
    assert late["t"] == pytest.approx(102.401)
    assert tl.event_time(late) == pytest.approx(102.001)
    restarted = tl.get("truth", since=106.0)[0]  # on time: its own incarnation's offset (100.002), not 100.001
    assert tl.event_time(restarted) == pytest.approx(restarted["t"])
    recs = tl.get("truth", since=101.0)
    assert sent_times(recs) == pytest.approx([tl.event_time(r) for r in recs])


def test_timeline_selects_by_time_and_fields():
    tl = Timeline()
    for k in range(10):
        tl.add({"k": "cmd", "t": float(k), "snd": "base" if k % 2 else "fault"})
    assert [r["t"] for r in tl.get("cmd", since=3, until=7, snd="base")] == [3.0, 5.0, 7.0]
    assert tl.last("cmd", snd="fault")["t"] == 8.0
    assert tl.last("truth") is None and tl.get("truth") == []


def test_deadlines_are_designs_from_the_scenario(tmp_path):
    dl = Deadlines.of(load(write_scenario(tmp_path)))
    assert dl.brake == pytest.approx(0.05)  # plant: 50 ms without torque
    assert dl.base_timeout == pytest.approx(1.5)  # three base periods at 2 Hz
    assert dl.stale == pytest.approx(1.0)  # 0.5 s threshold, seen at the next 2 Hz step
    assert dl.hold == pytest.approx(0.5 + 1 / 65)
    assert 0 < dl.settle < 1.0


def test_the_fault_scenario_keeps_a_margin_between_the_field_and_contact(tmp_path):
    sc, paper = load(write_scenario(tmp_path)), resolve("paper").params.paper
    P = sc.params.paper
    assert P.R_L > sc.params.plant.base_radius + 0.05  # contact is a fault, not a near miss
    assert P.R_L > paper.R_L and P.R_U > paper.R_U  # widened from the paper's, as the file says
    # and the field acts: each of the three obstacles comes within R_U of the base's track (the start's offset from
    # the path, carried along it), so a fault can hit while the base is being pushed off an obstacle
    y_track = sc.base_start[1]
    assert len(sc.obstacles) == 3
    for o in sc.obstacles:
        assert o.distance(np.array([o.centre[0], y_track])) < P.R_U, o


def test_the_fault_scenario_runs_the_laser_localisation_and_the_probe_sees_its_estimates(tmp_path):
    """The workload has the localisation on (so base/pose_est is published, and the bad-input row floods it too),
    and the probe turns an estimate into an ``est`` record with its landmark count."""
    from common.messages import PoseEst
    from common.topics import in_use
    from deploy.faults.probe import OBSERVED, _record

    params = load(write_scenario(tmp_path)).params
    assert params.localisation.landmarks and in_use("base/pose_est", params)
    assert "base/pose_est" in OBSERVED
    m = PoseEst(1.0, 2.0, 0.5, 1.1, 2.1, 0.4, 0.01, 0.02, 0.003, landmarks=2, seq=4, stamp=9.0, sender="base",
                inc=77)
    rec = _record("base/pose_est", m, 10.0)
    assert rec == {"k": "est", "t": 10.0, "st": 9.0, "snd": "base", "seq": 4, "inc": 77, "x": 1.0, "y": 2.0,
                   "th": 0.5, "n": 2, "sd": [0.01, 0.02, 0.003]}


def test_the_catalogue_covers_every_layout_and_selection_names_the_unknown():
    assert {f.layout for f in FAULTS.values()} == set(LAYOUTS)
    assert all(f.expected and f.name for f in FAULTS.values())
    default = select()
    assert default and not any(f.long for f in default)
    assert any(f.long for f in select(long=True))
    assert [f.name for f in select(["stall 2.5 s", "bad input"])] == ["bad input", "stall 2.5 s"]  # catalogue order
    with pytest.raises(KeyError, match="no such fault"):
        select(["no such fault"])


def test_the_matrix_is_one_markdown_row_per_fault_with_failures_spelled_out():
    rows = [Row("a | b", "x", "seen", "brake 0.06 s", "yes, 1.0 s", excursion="0.012 m (z 0.003 m); bound 0.2 m"),
            Row("c", "y", "seen", ok=False, problems=["late", "no rest"])]
    lines = matrix(rows).splitlines()
    assert lines[0].startswith("| fault | expected | observed | time to safe state | recovered | gripper excursion "
                               "(bound) | holds |")
    assert len(lines) == 4 and "a \\| b" in lines[2] and lines[2].endswith("| 0.012 m (z 0.003 m); bound 0.2 m | yes |")
    assert "**NO**: late; no rest" in lines[3]


def test_a_skipped_layout_is_reported_as_skipped_never_as_holding(monkeypatch, tmp_path):
    """``remanip fault run`` where the layout cannot run (no network namespaces): every row says skipped, with
    the reason, in the matrix and in the summary "H hold, F fail, S skipped"; none is counted as holding."""
    from typer.testing import CliRunner

    from deploy.cli import app
    from deploy.cli.exits import NOT_CHECKED
    from deploy.netsim import netns

    monkeypatch.setattr(netns, "unavailable", lambda: "no network namespaces (test)")
    n = len(select(layout="udp"))
    res = CliRunner().invoke(app, ["fault", "run", "--layout", "udp", "--workdir", str(tmp_path),
                                   "--markdown", str(tmp_path / "m.md")])
    assert res.exit_code == NOT_CHECKED, res.output  # nothing failed, but nothing was checked: no pass
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| ") and "| fault |" not in ln]
    assert len(rows) == n > 0
    assert all(ln.endswith("| skipped |") and "no network namespaces (test)" in ln for ln in rows), rows
    assert f"0 hold, 0 fail, 0 not checked, {n} skipped" in res.stdout
    assert "rows hold" not in res.stdout
    assert f"0 hold, 0 fail, 0 not checked, {n} skipped" in (tmp_path / "m.md").read_text()


def test_the_summary_counts_holding_failing_and_skipped_rows_apart():
    from deploy.faults.runner import summary

    rows = [Row("a", "x"), Row("b", "y", ok=False, problems=["late"]),
            Row("c", "z", ok=False, problems=["known defect: d"]), Row("d", "w", ok=False, skipped="no root"),
            Row("e", "v", unchecked=["excursion: no ground truth"])]
    assert [r.status for r in rows] == ["holds", "fails", "fails", "skipped", "not checked"]
    assert summary(rows) == ("1 hold, 2 fail, 1 not checked, 1 skipped; NOT holding: b, c (known defect); "
                             "not checked: e")
    assert matrix(rows).splitlines()[-2].endswith("| skipped |")
    assert matrix(rows).splitlines()[-1].endswith("| not checked: excursion: no ground truth |")
