"""``remanip replay --publish``: a recording played onto a real Zenoh mesh, received by a real joiner."""

from __future__ import annotations

import threading
import time

import pytest

from common.clock import WallClock
from common.zenoh_config import free_port
from deploy.bag.publish import play
from deploy.bag.read import open_bag
from deploy.run.process import BusOptions
from deploy.scenarios import resolve
from deploy.simulate import simulate

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
ROBOT = "bagplay"  #: a robot name of its own: no live run of it, no clash with other tests' run files


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("play")
    simulate(resolve("tracking"), duration=1.0, record=d, bus=True)
    return open_bag(d)


def _play(bag, port, **kw):
    out: list[str] = []
    th = threading.Thread(target=lambda: out.append(play(bag, port=port, robot=ROBOT, echo=lambda s: None,
                                                          lead_s=2.0, **kw)), daemon=True)
    th.start()
    return th, out


def test_a_joiner_receives_the_recording_as_from_a_running_system(bag):
    """Every joint state of the recording reaches a tool that joins the mesh, as it joins a run; the end of the
    recording ends the player."""
    want = sum(1 for r in bag.records if r.topic == "plant/joint_state")
    port = free_port(span=4)
    th, out = _play(bag, port)
    got: list[int] = []
    joiner = BusOptions(robot=ROBOT, port=port).open(WallClock(), "joiner")
    try:
        joiner.subscribe("plant/joint_state", lambda m: got.append(m.seq))
        th.join(60)
        time.sleep(0.3)
    finally:
        joiner.close()
    assert not th.is_alive() and out and out[0].startswith("replay: end of the recording"), out
    assert len(got) >= 0.99 * want, (len(got), want)
    assert got == sorted(got), "joint states out of order"


def test_stop_ends_the_playback_early(bag):
    port = free_port(span=4)
    stop = threading.Event()
    th, out = _play(bag, port, stop=stop)
    time.sleep(2.5)
    stop.set()
    th.join(10)
    assert not th.is_alive() and out and "stopped" in out[0], out
