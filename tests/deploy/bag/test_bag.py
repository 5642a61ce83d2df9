"""The bus recording of an in-process run, read back with the mcap package's own reader, and replayed.

One short recorded run of the tracking scenario (virtual clock) serves every test; the replays re-run each node
on it and must give its outputs back byte for byte; a changed gain must show where it first changes them.
"""

from __future__ import annotations

import json
from pathlib import Path

import msgpack
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from common.messages import HEADER, SCHEMA_VERSION, TOPICS, Health
from deploy.bag import schema
from deploy.bag.read import BagError, open_bag
from deploy.bag.record import BagWriter
from deploy.bag.replay import loop_start, replay, scenario_for
from deploy.cli import app
from deploy.scenarios import resolve
from deploy.simulate import simulate

T_RUN = 3.0  #: [s] simulated: the first odometry, scans, base commands, three health messages of every node


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(run directory, the in-memory bus's own count of what was sent per topic)."""
    d = tmp_path_factory.mktemp("bag")
    res = simulate(resolve("tracking"), duration=T_RUN, record=d, bus=True)
    sent = {}
    for node in res.nodes.values():
        for key, n in node.bus.link_counts().items():
            topic, _, what = key.rpartition(":")
            if what == "sent":
                sent[topic] = sent.get(topic, 0) + n
    return d, sent


def test_the_mcap_reader_sees_every_message_sent(recorded):
    """Read with the mcap package's own reader: a channel per topic and sender, the counts of what the nodes
    published (stop()'s final commands included), msgpack messages, a JSON schema per type."""
    d, sent = recorded
    with open(d / "bus.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts: dict[str, int] = {}
        for cid, ch in summary.channels.items():
            topic = ch.topic.removeprefix("remanip/xr4000/")
            counts[topic] = counts.get(topic, 0) + summary.statistics.channel_message_counts[cid]
            assert ch.message_encoding == "msgpack"
            assert ch.metadata["sender"] == topic.split("/")[0]
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
        n = 0
        for sch, ch, msg in reader.iter_messages():
            d_msg = msgpack.unpackb(msg.data, raw=False)
            js = json.loads(sch.data)
            assert set(js["required"]) <= set(d_msg), (ch.topic, js["required"], sorted(d_msg))
            assert d_msg["v"] == SCHEMA_VERSION
            n += 1
    assert counts == {t: n for t, n in sent.items() if n}
    assert n == sum(counts.values())
    assert counts["plant/joint_state"] > 1000 * (T_RUN - 0.01)


def test_the_json_schema_follows_the_spec():
    for cls in schema.message_types():
        js = schema.json_schema(cls)
        assert js["title"] == f"remanip.{cls.__name__}"
        assert list(js["properties"]) == ["v", *(h for h, _k in HEADER), *cls.SPEC]
        assert set(js["required"]) == {"v", *(h for h, _k in HEADER), *(set(cls.SPEC) - cls.OPTIONAL)}
    q = schema.json_schema(TOPICS["plant/joint_state"])["properties"]["q"]
    assert (q["minItems"], q["maxItems"]) == (6, 6)
    assert schema.json_schema(Health)["properties"]["counters"]["type"] == "object"


@pytest.mark.parametrize("kind", ["plant", "arm", "base"])
def test_an_in_process_recording_replays_bit_identical(recorded, kind):
    d, _ = recorded
    bag = open_bag(d)
    sc, changed = scenario_for(bag)
    res = replay(bag, kind, sc, changed)
    assert res.first is None, res.lines()
    assert res.divergences == 0
    for r in res.topics.values():
        assert r.recorded > 0 and r.identical == r.compared == r.recorded and not r.extra, r


def test_a_changed_gain_shows_its_first_divergence(recorded):
    """kp of joint 3 changed: the arm's second torque (the first one answering an error) differs in tau[2]."""
    d, _ = recorded
    bag = open_bag(d)
    kp = list(bag.scenario.get("arm", {}).get("kp", resolve("tracking").params.arm.kp))
    kp[2] *= 1.01
    sc, changed = scenario_for(bag, sets=[f"arm.kp={json.dumps(kp)}"])
    res = replay(bag, "arm", sc, changed)
    assert res.first is not None and res.divergences > 0
    assert (res.first.topic, res.first.field) == ("arm/joint_torque", "tau[2]")
    assert res.first.recorded != res.first.replayed
    assert changed == [f"arm.kp = {json.dumps(kp)}"]


def test_cli_replay_reports_zero_divergences_and_a_changed_gain(recorded):
    d, _ = recorded
    out = CliRunner().invoke(app, ["replay", str(d), "--node", "base"])
    assert out.exit_code == 0, out.output
    assert out.output.strip().splitlines()[-1] == "0 divergences"
    out = CliRunner().invoke(app, ["replay", str(d), "--node", "base", "--set", "base.gain_heading=9.5"])
    assert out.exit_code == 2 and out.output.count("\n") == 1 and "gain_heading" in out.output, out.output
    info = CliRunner().invoke(app, ["replay", str(d)])
    assert info.exit_code == 0 and "remanip/xr4000/plant/joint_state" in info.output


def test_simulate_no_bus_writes_no_recording(tmp_path):
    out = CliRunner().invoke(app, ["simulate", "-s", "tracking", "--duration", "0.2", "--record", str(tmp_path),
                                   "--no-bus", "-q"])
    assert out.exit_code in (0, 1), out.output  # the path is not done in 0.2 s
    assert (tmp_path / "summary.json").is_file() and not (tmp_path / "bus.mcap").exists()


# ---------------------------------------------------------------- bad input: one line, a non-zero exit

def _cli_error(path: Path, *args: str) -> str:
    out = CliRunner().invoke(app, ["replay", str(path), *args])
    assert out.exit_code == 2, out.output
    lines = out.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), out.output
    return lines[0]


def test_a_truncated_recording_is_refused(recorded, tmp_path):
    d, _ = recorded
    data = (d / "bus.mcap").read_bytes()
    cut = tmp_path / "bus.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert "truncated or damaged" in _cli_error(tmp_path, "--node", "arm")
    with pytest.raises(BagError, match="truncated"):
        open_bag(cut)


def test_a_file_that_is_not_mcap_is_refused(tmp_path):
    (tmp_path / "bus.mcap").write_text("not a recording\n")
    assert "not an MCAP file" in _cli_error(tmp_path, "--node", "arm")
    assert "no such file" in _cli_error(tmp_path / "nowhere")
    (tmp_path / "run").mkdir()
    assert "no bus.mcap" in _cli_error(tmp_path / "run")


def test_a_foreign_mcap_file_is_refused(tmp_path):
    with open(tmp_path / "bus.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone else")
        sid = w.register_schema("std_msgs/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", "cdr", sid)
        w.add_message(cid, log_time=1, data=b"\x00\x01", publish_time=1)
        w.finish()
    assert "not a remanip bus recording" in _cli_error(tmp_path, "--node", "arm")


def _bag_with(path: Path, topics: list[str], schema_version: int = SCHEMA_VERSION) -> None:
    """A small recording made by the project's writer: one message of each topic, from the real codec."""
    import numpy as np

    from common.messages import encode
    from deploy.telemetry.recording import scenario_to_dict

    w = BagWriter(path, "xr4000", "simulate", "virtual", scenario_to_dict(resolve("tracking")))
    if schema_version != SCHEMA_VERSION:  # rewrite the metadata record as another version's writer would
        w._w.add_metadata(schema.META, {"bag_version": "1", "schema_version": str(schema_version),
                                        "robot": "xr4000", "mode": "simulate", "clock": "virtual",
                                        "scenario": "{}"})
    for i, topic in enumerate(topics):
        cls = TOPICS[topic]
        msg = cls(**{n: (np.zeros(k[1]) if isinstance(k, tuple) else 0.0 if k == "f" else False if k == "b" else 0)
                     for n, k in cls.SPEC.items()})
        msg.sender, msg.seq, msg.inc = topic.split("/")[0], i + 1, 1
        w.write(topic, encode(msg), 0.001 * i, i * 10**6, msg.sender, msg.seq, 1, None, i)
    w.close()


def test_another_schema_version_is_refused(tmp_path):
    _bag_with(tmp_path / "bus.mcap", ["plant/joint_state"], schema_version=SCHEMA_VERSION - 1)
    # two metadata records: the reader keeps the last one of the name, as a writer of that version leaves it
    line = _cli_error(tmp_path, "--node", "arm")
    assert f"wire schema version '{SCHEMA_VERSION - 1}'" in line


def test_a_node_without_inputs_in_the_recording_is_refused(tmp_path):
    _bag_with(tmp_path / "bus.mcap", ["arm/gripper_ref", "base/cmd_vel"])
    assert "no inputs of the arm" in _cli_error(tmp_path, "--node", "arm")
    line = _cli_error(tmp_path, "--node", "plant")  # its input base/cmd_vel is there, but none of its outputs
    assert "no messages of the plant" in line


def test_bad_options_are_one_line_errors(recorded):
    d, _ = recorded
    assert "--node must be plant, arm or base" in _cli_error(d, "--node", "telemetry")
    assert "--set" in _cli_error(d, "--set", "arm.kp=1")
    assert "expected KEY=VALUE" in _cli_error(d, "--node", "arm", "--set", "arm.kp")
    assert "no section 'armm'" in _cli_error(d, "--node", "arm", "--set", "armm.kp=1")
    assert "arm.kp" in _cli_error(d, "--node", "arm", "--set", "arm.kp=3")


def test_loop_start_finds_the_phase_under_lateness():
    """Stamps t0 + n T + lateness (>= 0), the first tick late and one tick missing: t0 comes back."""
    t0, T = 100.25, 1 / 65
    late = [0.004, 0.0002, 0.0, 0.0011, 0.0003]
    stamps = [t0 + n * T + e for n, e in zip((0, 1, 2, 4, 5), late)]
    assert loop_start(stamps, T) == pytest.approx(t0, abs=1e-9)


def test_the_plant_replays_bit_identical_under_an_emulated_link(tmp_path):
    """simulate --link-delay/--link-jitter/--link-loss: the delayed topics are recorded when delivered; the plant's
    replay still gives every output back byte for byte."""
    from common.bus import Link

    sc = resolve("tracking")
    simulate(sc, duration=1.5, record=tmp_path, bus=True, link=Link(0.005, 0.002, 0.01, seed=sc.seed))
    bag = open_bag(tmp_path)
    from deploy.factory import CROSS_HOST_TOPICS

    assert bag.delayed == set(CROSS_HOST_TOPICS) and "plant/joint_state" not in bag.delayed
    res = replay(bag, "plant", scenario_for(bag)[0])
    assert res.divergences == 0, res.lines()


def test_publish_refuses_to_play_onto_a_live_run(recorded, tmp_path, monkeypatch):
    """A run file of a live run of the robot (this process stands for its launcher): one line, exit 2, no session."""
    from deploy.run import runfile

    monkeypatch.setenv("REMANIP_RUN_DIR", str(tmp_path))
    d, _ = recorded
    runfile.write("xr4000", ["--port", "7447"], {"plant": 7447}, "tracking", "loopback mesh")
    try:
        assert "is live" in _cli_error(d, "--publish")
    finally:
        runfile.remove("xr4000")
