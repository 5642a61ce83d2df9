"""The telemetry bridge: a real message stream in, a Rerun recording out, read back with RrdReader."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from common.bus import InMemoryBus
from common.clock import VirtualClock, WallClock
from common.errors import BusError
from common.messages import Truth
from common.node import run_wall
from deploy.telemetry.bridge import ENTITIES, Sink, TelemetryBridge
from deploy.telemetry.recording import entity_paths, read_all, read_scalars

RERUN = Path(sys.executable).parent / "rerun"


def test_every_contract_entity_is_on_sim_time(synthetic):
    ep = entity_paths(synthetic.rrd)
    for e in ENTITIES:
        assert ep.get(e) == ["sim_time"], f"{e}: {ep.get(e)}"
    for e in ("world/base", "world/transforms", "world/gripper", "world/ref", "world/laser", "state/odom",
              "state/cmd_vel"):
        assert "sim_time" in ep.get(e, []), e
    for e in ("world/path", "world/obstacles/0", "world/base/footprint"):
        assert e in ep, e  # static
    assert any(e.startswith("world/trails/base/") for e in ep)
    assert ep.get("health/plant/counters/truths") == ["sim_time"]
    assert "health/plant/counters/quiet" not in ep  # a health series that never left zero is not logged


def test_health_counters_are_logged_once_a_second(synthetic):
    t, v = read_scalars(synthetic.rrd, "health/plant/counters/truths")
    assert np.all(np.diff(t) == pytest.approx(1.0, abs=1e-6))
    assert np.all(np.diff(v[:, 0]) > 0)  # 65 truths a second


def test_rrd_file_has_a_footer_and_passes_rerun_verify(synthetic):
    assert RrdReader(synthetic.rrd).store() is not None  # store() needs the footer written on close
    if not RERUN.exists():
        pytest.skip(f"no rerun CLI at {RERUN}")
    r = subprocess.run([str(RERUN), "rrd", "verify", str(synthetic.rrd)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]


def test_truth_entities_read_back_exactly(synthetic):
    tr = synthetic.truth
    for entity, cols in (("state/base", slice(1, 4)), ("state/gripper", slice(6, 9)), ("metrics/clearance", 9)):
        t, v = read_scalars(synthetic.rrd, entity)
        np.testing.assert_allclose(t, tr[:, 0], rtol=0, atol=1e-9)  # Rerun keeps durations in integer ns
        assert np.array_equal(v, tr[:, cols].reshape(len(tr), -1)), entity
    t, v = read_scalars(synthetic.rrd, "metrics/base_speed")
    assert np.array_equal(v[:, 0], np.hypot(tr[:, 4], tr[:, 5]))


def test_reference_entities_pair_each_truth_with_the_reference_of_its_tick(synthetic):
    """The fake arm publishes before the fake plant at each tick, so the pairing is same-time."""
    tr, ref = synthetic.truth, synthetic.ref
    assert np.array_equal(tr[:, 0], ref[:, 0])
    data = read_all(synthetic.rrd)
    t, s = data["metrics/s"]
    np.testing.assert_allclose(t, tr[:, 0], atol=1e-9)
    assert np.array_equal(s[:, 0], ref[:, 4])
    assert np.array_equal(data["metrics/C"][1][:, 0], ref[:, 5])
    assert np.array_equal(data["state/ref"][1], ref[:, 1:4])
    np.testing.assert_allclose(data["metrics/gripper_error"][1][:, 0], tr[:, 10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data["metrics/gripper_error_est"][1][:, 0], 0.001, rtol=0, atol=1e-12)


def test_reference_base_distances_use_the_true_joint1_axis(synthetic):
    """r_b = (x, y, 0) + Rz(theta) mount_xy, computed here by hand, one sample at a time."""
    tr, ref = synthetic.truth, synthetic.ref
    data = read_all(synthetic.rrd)
    mx, my = synthetic.mount_xy
    for k in range(0, len(tr), 97):
        x, y, th = tr[k, 1:4]
        rb = np.array([x + math.cos(th) * mx - math.sin(th) * my, y + math.sin(th) * mx + math.cos(th) * my, 0.0])
        d = ref[k, 1:4] - rb
        assert data["metrics/ref_base_cyl"][1][k, 0] == pytest.approx(math.hypot(d[0], d[1]), abs=1e-12)
        assert data["metrics/ref_base_sph"][1][k, 0] == pytest.approx(float(np.linalg.norm(d)), abs=1e-12)


def test_truth_before_its_reference_pairs_with_the_previous_reference(recorder, tmp_path):
    run = recorder(tmp_path, arm_first=False, t_end=3.0)
    t, s = read_scalars(run.rrd, "metrics/s")
    # the first truth (t = 0) has no reference yet; truth k pairs with reference k - 1
    np.testing.assert_allclose(t, run.truth[1:, 0], atol=1e-9)
    assert np.array_equal(s[:, 0], run.ref[:-1, 4])
    assert len(read_scalars(run.rrd, "metrics/clearance")[0]) == len(run.truth)


def test_buffers_are_flushed_periodically(recorder, tmp_path):
    run = recorder(tmp_path, t_end=5.0, flush_s=0.5)
    assert run.bridge._truth.n == 0  # emptied by the last flush (stop)
    assert len(run.bridge._truth.a) <= 1024  # never grew: at most 0.5 s of rows between flushes
    assert len(read_scalars(run.rrd, "metrics/clearance")[0]) == len(run.truth)


def test_scene_and_laser_rates(synthetic):
    def rows(entity):
        return sum(c.num_rows for c in RrdReader(synthetic.rrd).stream()
                   if c.entity_path == "/" + entity and not c.is_static)

    assert rows("world/gripper") == pytest.approx(10 * synthetic.t_end, abs=2)  # scene_hz = 10
    assert rows("world/laser") == pytest.approx(10 * synthetic.t_end, abs=2)  # scan_hz = 10
    assert rows("world/transforms") == 7 * len(synthetic.truth)  # root + 6 joints at every truth sample


def test_events_mark_the_reference_waiting_and_the_path_done(synthetic):
    texts = []
    for c in RrdReader(synthetic.rrd).stream():
        if c.entity_path == "/events":
            rb = c.to_record_batch()
            texts += [row[0] for row in rb.column("TextLog:text").to_pylist()]
    assert texts == ["reference waits (C = 0)", "reference moves again (C > 0)", "path completed (s = 1)"]


def test_no_sink_costs_nothing_and_writes_nothing(tmp_path, monkeypatch, synthetic_sc):
    monkeypatch.chdir(tmp_path)
    clock = VirtualClock()
    hub = InMemoryBus(clock)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), synthetic_sc, Sink())
    pub = hub.view("plant").publisher("plant/truth")
    for k in range(10):
        clock.t = k / 65
        pub.put(Truth(t=clock.t, base=np.zeros(3), v_b=np.zeros(2), r_g=np.zeros(3), q=np.zeros(6), clearance=1.0))
    bridge.stop()
    assert not bridge.rec.is_enabled()
    assert list(tmp_path.iterdir()) == []


def test_spawn_without_a_display_says_what_to_do(monkeypatch, synthetic_sc):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("display detection is for Linux")
    clock = VirtualClock()
    with pytest.raises(BusError, match="--serve"):
        TelemetryBridge(clock, InMemoryBus(clock).view("telemetry"), synthetic_sc, Sink(spawn=True))


@pytest.mark.timeout(60)
def test_wall_clock_bridge_loses_nothing_to_concurrent_publishers(tmp_path, synthetic_sc):
    """Messages arrive on another thread while the bridge flushes on its own (run_wall)."""
    clock = WallClock()
    hub = InMemoryBus(clock)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), synthetic_sc, Sink(save=tmp_path / "t.rrd"),
                             flush_s=0.1)
    pub = hub.view("plant").publisher("plant/truth")
    stop, quiet = threading.Event(), threading.Event()
    sent = []

    def publish() -> None:
        k = 0
        while not quiet.is_set():
            t = k / 65
            pub.put(Truth(t=t, base=np.array([t, 0.0, 0.0]), v_b=np.zeros(2), r_g=np.zeros(3), q=np.zeros(6),
                          clearance=1.0))
            sent.append(t)
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=publish)
    th.start()
    runner = threading.Thread(target=run_wall, args=(bridge, clock, stop), kwargs={"gc_in_slack": False})
    runner.start()
    time.sleep(0.8)
    quiet.set()
    th.join()  # the last message is in before the bridge stops
    stop.set()
    runner.join()  # run_wall calls bridge.stop()
    t, v = read_scalars(tmp_path / "t.rrd", "state/base")
    assert len(t) == len(sent) > 50
    np.testing.assert_allclose(v[:, 0], sent, atol=1e-12)


def _transforms(rrd) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """child frame -> (t [s], translation (n, 3), quaternion xyzw (n, 4)) of world/transforms, with its parents."""
    out: dict[str, list] = {}
    for c in RrdReader(rrd).stream():
        if c.entity_path != "/world/transforms" or c.is_static:
            continue
        rb = c.to_record_batch()
        t = np.array(rb.column("sim_time").cast("int64").to_pylist()) / 1e9
        child = [v[0] for v in rb.column("Transform3D:child_frame").to_pylist()]
        parent = [v[0] for v in rb.column("Transform3D:parent_frame").to_pylist()]
        tr = np.array([v[0] for v in rb.column("Transform3D:translation").to_pylist()])
        quat = np.array([v[0] for v in rb.column("Transform3D:quaternion").to_pylist()])
        for k, name in enumerate(child):
            out.setdefault(name, []).append((t[k], parent[k], tr[k], quat[k]))
    return {n: (np.array([r[0] for r in rows]), {r[1] for r in rows}, np.array([r[2] for r in rows]),
                np.array([r[3] for r in rows])) for n, rows in out.items()}


def test_the_robot_model_is_logged_once_and_moves_with_the_truth(synthetic):
    """The URDF's link geometry is static under world/xr4000_puma560/visual_geometries; world/transforms poses
    base_link from the true base pose and every link from the true q (FakePlant: q1 = 0.3 sin(0.2 t))."""
    from deploy.telemetry import urdf

    geometry = [c.entity_path for c in RrdReader(synthetic.rrd).stream()
                if "/visual_geometries/" in c.entity_path and c.is_static]
    for link in (urdf.ROOT, urdf.SHOULDER, *urdf.LINKS):
        assert any(f"/visual_geometries/{link}/" in p for p in geometry), link
    tf = _transforms(synthetic.rrd)
    assert set(tf) == {urdf.ROOT, *urdf.LINKS}
    t, parents, trans, quat = tf[urdf.ROOT]
    assert parents == {"tf#/world"}
    np.testing.assert_allclose(t, synthetic.truth[:, 0], atol=1e-9)
    np.testing.assert_allclose(trans[:, :2], synthetic.truth[:, 1:3], atol=1e-6)
    np.testing.assert_allclose(2 * np.arctan2(quat[:, 2], quat[:, 3]), synthetic.truth[:, 3], atol=1e-6)
    t, parents, _, quat = tf[urdf.LINKS[0]]
    assert parents == {urdf.SHOULDER}
    np.testing.assert_allclose(2 * np.arctan2(quat[:, 2], quat[:, 3]), 0.3 * np.sin(0.2 * t), atol=1e-6)
    assert np.ptp(quat[:, 2]) > 0.1  # it moves over the run
    _, parents, _, quat = tf[urdf.LINKS[1]]
    assert parents == {urdf.LINKS[0]} and np.ptp(quat, axis=0).max() < 1e-6  # q2 = 0.4 throughout


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_headless_viewer_shows_the_recording(synthetic, tmp_path):
    """What a user sees: the real viewer renders the .rrd (blueprint included) to a PNG that is not blank."""
    if not RERUN.exists() or shutil.which(str(RERUN)) is None:
        pytest.skip(f"no rerun binary at {RERUN}")
    png = tmp_path / "viewer.png"
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = subprocess.run([str(RERUN), "--headless", "--bind", "127.0.0.1", "--port", str(port), "--window-size",
                        "1280x800", "--screenshot-to", str(png), str(synthetic.rrd)],
                       capture_output=True, text=True, timeout=90)
    if r.returncode != 0 or not png.exists():
        why = next((ln for ln in r.stderr.splitlines() if "panicked" in ln or "rror" in ln), r.stderr[-300:])
        pytest.skip(f"the rerun viewer cannot render on this machine (exit {r.returncode}): {why.strip()}")
    import matplotlib.image as mpimg

    img = mpimg.imread(str(png))
    assert img.shape[0] >= 700 and img.shape[1] >= 1200
    rgb = img[..., :3].reshape(-1, 3)
    assert rgb.std() > 0.02
    assert len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 50  # plots, scene and text, not a flat fill


def test_the_recording_carries_the_blueprint(synthetic):
    """The .rrd opens ready to read: the scene and the plots are in the stored blueprint."""
    reader = RrdReader(synthetic.rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    names = set()
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        for col in rb.schema.names:
            if col.endswith(":display_name"):
                names.update(v[0] for v in rb.column(col).to_pylist() if v)
    assert {"Scene", "Plots", "Gripper error [m]", "Clearance to the obstacles [m] (R_L, R_U)",
            "Base speed [m/s] (V_max)", "Path parameter s [-], coordination factor C [-]",
            "Reference-base distance [m] (dead zone R_LG..R_UG)"} <= names


def test_serving_on_a_busy_port_is_refused_with_the_port(synthetic_sc):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        clock = VirtualClock()
        with pytest.raises(BusError, match=str(port)):
            TelemetryBridge(clock, InMemoryBus(clock).view("telemetry"), synthetic_sc, Sink(serve=True, port=port))


def test_references_pair_with_truth_by_plant_time_not_by_arrival(tmp_path, synthetic_sc):
    """A starved bridge gets references in a burst ahead of the truth of their moment: each truth sample must
    still pair with the newest reference whose joint state (t_plant) is not later than the truth's stamp."""
    from common.messages import GripperRef

    clock = VirtualClock()
    hub = InMemoryBus(clock)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), synthetic_sc, Sink(save=tmp_path / "t.rrd"))
    arm, plant = hub.view("arm").publisher("arm/gripper_ref"), hub.view("plant").publisher("plant/truth")
    z3 = np.zeros(3)
    for i in range(10):  # all references arrive at once, at t = 0, for plant times 0.0 .. 0.9
        arm.put(GripperRef(r_dg=np.array([float(i), 0.0, 0.0]), s=i / 10, C=1.0, r_g=z3, r_b=z3, t_plant=0.1 * i))

    def truth(k: int) -> None:
        plant.put(Truth(t=clock.now(), base=z3, v_b=np.zeros(2), r_g=z3, q=np.zeros(6), clearance=1.0))

    for k in range(10):
        clock.call_at(0.05 + 0.1 * k, lambda k=k: truth(k))
    clock.run_until(1.0)
    bridge.stop()
    t, ref = read_scalars(tmp_path / "t.rrd", "state/ref")
    np.testing.assert_allclose(t, 0.05 + 0.1 * np.arange(10), atol=1e-9)
    np.testing.assert_array_equal(ref[:, 0], np.arange(10.0))  # truth k with reference k, not with the last one


class _Shifted:
    """A restarted process's clock: the hub's virtual time minus ``offset`` [s] (its own clock starts again)."""

    virtual = True

    def __init__(self, clock: VirtualClock, offset: float) -> None:
        self.clock, self.offset = clock, offset

    def now(self) -> float:
        return self.clock.now() - self.offset


@pytest.mark.parametrize("new_offset", [-100.0, 8.0], ids=["same_host_clock", "clock_from_zero"])
def test_references_from_before_a_plant_restart_never_pair_with_the_new_truth(tmp_path, synthetic_sc, new_offset):
    """The plant runs at plant time 100 .. 102 s with references x = 1 (the arm queued some ahead of the truth,
    up to 102.4 s), falls silent for 6 s (a restart), and comes back as a new incarnation: on the same host's
    monotonic clock (its stamps go on from 108 s, past the old references), or on a clock begun at 0; the arm's
    first new reference (x = 2) is for the new plant's time 0.5 s after its start. Truth of the new plant before
    that has no reference (neither the last one held nor those queued from before); from then on, only new
    references."""
    from common.messages import GripperRef

    clock = VirtualClock()
    hub = InMemoryBus(clock)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), synthetic_sc, Sink(save=tmp_path / "t.rrd"))
    arm = hub.view("arm").publisher("arm/gripper_ref")
    old_plant, new_plant = hub.view("plant"), hub.view("plant")
    old_plant.clock, new_plant.clock = _Shifted(clock, -100.0), _Shifted(clock, new_offset)
    z3 = np.zeros(3)

    def ref(x: float, t_plant: float) -> None:
        arm.put(GripperRef(r_dg=np.array([x, 0.0, 0.0]), s=0.1, C=1.0, r_g=z3, r_b=z3, t_plant=t_plant))

    pubs = {id(v): v.publisher("plant/truth") for v in (old_plant, new_plant)}

    def truth(view) -> None:
        pubs[id(view)].put(Truth(t=view.clock.now(), base=z3, v_b=np.zeros(2), r_g=z3, q=np.zeros(6), clearance=1.0))

    for k in range(25):  # references every 0.1 s of plant time 100.0 .. 102.4, sent ahead of their truth
        clock.call_at(0.1 * k - 0.45 if k >= 5 else 0.0, lambda k=k: ref(1.0, 100.0 + 0.1 * k))
    for k in range(20):  # old truth at 100.05 .. 101.95 s
        clock.call_at(0.05 + 0.1 * k, lambda: truth(old_plant))
    for k in range(20):  # new truth from hub time 8.05 s on
        clock.call_at(8.05 + 0.1 * k, lambda: truth(new_plant))
    for k in range(5, 20):  # new references from the new plant's time at hub time 8.5 s on
        clock.call_at(8.0 + 0.1 * k - 0.01, lambda k=k: ref(2.0, 8.0 + 0.1 * k - new_offset))
    clock.run_until(10.5)
    bridge.stop()
    t, r_dg = read_scalars(tmp_path / "t.rrd", "state/ref")
    t_truth, _ = read_scalars(tmp_path / "t.rrd", "metrics/clearance")
    t_new0 = 8.05 - new_offset  # the new plant's first truth
    assert len(t_truth) == 40 and np.sum(np.abs(t_truth - t_new0) < 1.95) == 20, "every truth sample recorded"
    new = np.abs(t - t_new0) < 1.95
    assert np.all(r_dg[~new, 0] == 1.0) and (~new).sum() == 20
    assert np.all(r_dg[new, 0] == 2.0), f"new truth paired with references from before the restart: {r_dg[new, 0]}"
    np.testing.assert_allclose(t[new], t_new0 + 0.5 + 0.1 * np.arange(15), atol=1e-9)  # none before the first new
    assert bridge.counters["gripper_ref:before_restart"] == 5  # 102.0 .. 102.4: queued, dropped, counted


class _Wall:
    """A wall clock as the bridge sees one (not virtual), reading the hub's virtual time plus the host's uptime."""

    virtual = False

    def __init__(self, clock: VirtualClock, uptime: float) -> None:
        self.clock, self.uptime = clock, uptime

    def now(self) -> float:
        return self.clock.now() + self.uptime


def test_on_a_wall_clock_nothing_is_logged_before_the_first_truth(tmp_path, synthetic_sc):
    """A process's stamps are the host's monotonic clock (hours of uptime), not plant time: a command that comes
    before the first ground truth has no place on sim_time and is left out; once truth came, commands are placed
    at plant time as estimated from it."""
    from common.messages import CmdVel

    hub_clock = VirtualClock()
    wall = _Wall(hub_clock, 3600.0 * 5)
    hub = InMemoryBus(hub_clock)
    view = hub.view("telemetry")
    view.clock = wall
    bridge = TelemetryBridge(wall, view, synthetic_sc, Sink(save=tmp_path / "t.rrd"), flush_s=100.0)
    base, plant = hub.view("base"), hub.view("plant")
    base.clock = plant.clock = wall
    cmd, truth = base.publisher("base/cmd_vel"), plant.publisher("plant/truth")
    z3 = np.zeros(3)
    cmd.put(CmdVel(0.1, 0.0))
    hub_clock.t = 0.5
    truth.put(Truth(t=2.0, base=z3, v_b=np.zeros(2), r_g=z3, q=np.zeros(6), clearance=1.0))
    hub_clock.t = 0.75
    cmd.put(CmdVel(0.2, 0.0))
    bridge.stop()
    t, v = read_scalars(tmp_path / "t.rrd", "state/cmd_vel")
    assert list(v[:, 0]) == [0.2] and t[0] == pytest.approx(2.25)


def test_matched_landmarks_are_drawn_and_an_index_naming_no_obstacle_is_left_out_and_counted(tmp_path, synthetic_sc):
    """PoseEst.matched through the wire codec into ``world/landmarks/matched``: obstacle 0 drawn as its outline,
    an empty list as an empty row (the filter coasted), an estimate from an older sender (no ``matched`` key)
    as an empty row too; indices that name no obstacle of the scenario (7, 0.5, -1) are left out and counted."""
    import msgpack

    from common.messages import PoseEst, to_wire
    from deploy.telemetry.recording import read_strips

    clock = VirtualClock()
    hub = InMemoryBus(clock, codec=True)
    bridge = TelemetryBridge(clock, hub.view("telemetry"), synthetic_sc, Sink(save=tmp_path / "t.rrd"))
    base = hub.view("base")
    pub = base.publisher("base/pose_est")
    sent = ([0.0], [], [7.0, 0.0, 0.5, -1.0])
    for k, ids in enumerate(sent):
        clock.call_at(0.2 * (k + 1), lambda ids=ids: pub.put(PoseEst(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, landmarks=len(ids),
                                                                      matched=np.array(ids))))
    old = to_wire(PoseEst(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, seq=9, stamp=1.0, sender="base", inc=base.inc))
    del old["matched"]
    clock.call_at(1.0, lambda: bridge.bus._receive_bytes("base/pose_est", msgpack.packb(old)))  # as off the wire
    clock.run_until(1.5)
    bridge.stop()
    rows = read_strips(tmp_path / "t.rrd", "world/landmarks/matched")
    assert [len(r[1]) for r in rows] == [1, 0, 1, 0]
    assert [r[2] for r in rows] == [["landmark: obstacle 0"], [], ["landmark: obstacle 0"], []]
    assert not bridge.bus.drops, "the older sender's estimate is decoded, not dropped"
    (o,) = synthetic_sc.obstacles
    np.testing.assert_allclose(np.hypot(*(rows[0][1][0][:, :2] - np.array(o.centre)).T), o.radius, atol=1e-5)
    assert bridge.counters["pose_est:bad_landmark"] == 1
