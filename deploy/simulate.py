"""``remanip simulate``: every node of a scenario in one process, on a virtual clock.

The plant, arm and base nodes are the very classes ``remanip run`` starts as processes
(:func:`deploy.factory.make_node`); here they share one :class:`~common.clock.VirtualClock`
and an :class:`~common.bus.InMemoryBus`, so a run is deterministic (same scenario and
seed -> identical telemetry) and much faster than real time. Optional emulated link
delay, jitter and loss apply to the topics that cross hosts in the two-host profile.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from common.bus import InMemoryBus, Link
from common.clock import VirtualClock
from common.messages import GripperRef, Truth
from common.node import Node, run_virtual
from common.scenario import Scenario
from deploy.factory import CROSS_HOST_TOPICS, KINDS, SETTLE_S, make_node
from deploy.report.progress import Progress
from deploy.report.summary import finish_recording


@dataclass
class SimResult:
    """What an in-process run leaves: its nodes (for inspection), time reached, wall time, and the files."""

    scenario: Scenario
    nodes: dict[str, Node]
    t_end: float
    wall_s: float
    completed: bool
    run_dir: Path | None = None
    summary: dict = field(default_factory=dict)
    progress: Progress | None = None  #: s and the true gripper error over the run (deploy.report.progress)
    t_completed: float | None = None  #: [s] when the arm reported the path done (None: not done)

    @property
    def realtime_factor(self) -> float:
        return self.t_end / self.wall_s if self.wall_s > 0 else float("inf")


def simulate(scenario: Scenario, duration: float | None = None, record: Path | None = None,
             link: Link | None = None, codec: bool = False,
             on_progress: Callable[[float, float], None] | None = None, bus: bool = False) -> SimResult:
    """Run ``scenario`` in-process until the path is done (plus SETTLE_S) or ``duration`` [s].

    ``record``: a directory that receives telemetry.rrd, summary.json and the scenario.
    ``codec``: round-trip every message through the wire codec (slower; exercises validation).
    ``bus``: with ``record``, also every message of the bus in ``record/bus.mcap`` (deploy.bag.record).
    """
    t_max = scenario.duration if duration is None else duration
    clock = VirtualClock()
    links = {t: link for t in CROSS_HOST_TOPICS} if link is not None and not link.ideal else None
    hub = InMemoryBus(clock, codec=codec, links=links, link=Link(seed=scenario.seed))
    from deploy.bag.record import tap  # before the nodes' views: the recorder hears each message first

    bag = tap(hub, record, scenario) if record is not None and bus else None
    nodes: dict[str, Node] = {k: make_node(k, clock, hub.view(k), scenario) for k in KINDS}
    bridge = None
    if record is not None:
        from deploy.telemetry.bridge import Sink, TelemetryBridge
        from deploy.telemetry.recording import make_run_dir

        make_run_dir(record)
        bridge = TelemetryBridge(clock, hub.view("telemetry"), scenario, Sink(save=record / "telemetry.rrd"))
        nodes["telemetry"] = bridge
    monitor = hub.view("monitor")
    ref, truth = monitor.latest("arm/gripper_ref"), monitor.latest("plant/truth")
    done_at: list[float] = []
    prog = Progress(scenario.path.arc_length, repeat=scenario.repeat)

    def poll(t: float) -> None:
        r, tr = ref.value, truth.value
        if isinstance(r, GripperRef):
            e = float(((r.r_dg - tr.r_g) ** 2).sum()) ** 0.5 if isinstance(tr, Truth) else None
            prog.add(t, r.s, e)
        if on_progress is not None:
            on_progress(t, t_max)

    def stop() -> bool:
        msg = ref.value
        if isinstance(msg, GripperRef) and msg.done and not scenario.repeat:
            if not done_at:
                done_at.append(clock.now())
            return clock.now() >= done_at[0] + SETTLE_S
        return False

    wall0 = time.perf_counter()
    t_end = run_virtual(clock, list(nodes.values()), t_max, stop=stop, poll_every=0.05, on_progress=poll)
    if bag is not None:
        bag.end_of_run()
    for node in nodes.values():
        node.stop()
    if bag is not None:
        bag.close()
    wall = time.perf_counter() - wall0
    result = SimResult(scenario, nodes, t_end, wall, completed=bool(done_at), run_dir=record, progress=prog,
                       t_completed=done_at[0] if done_at else None)
    if record is not None:
        result.summary = finish_recording(record, scenario, wall)
    return result

