"""Building the nodes of a scenario: the one code path shared by ``simulate`` and ``run``.

``remanip simulate`` builds every node here on one virtual clock and an in-memory bus;
``remanip plant|arm|base`` builds one of them here on the wall clock and a Zenoh bus.
Neither mode has control logic of its own.
"""

from __future__ import annotations

import numpy as np

from common.bus import Bus
from common.clock import Clock
from common.frames import world_to_base
from common.node import Node
from common.scenario import Scenario
from common.topics import NODES, cross_host_inputs

KINDS = NODES  #: the node kinds :func:`make_node` builds: the control nodes (common.topics)
#: [s] a run (in-process or distributed) keeps going this long after the path is done, so the end state settles
#: into the recording
SETTLE_S = 1.0

#: topics a node receives from the other host of the two-host profile (common.topics; rt: plant + arm; linux: base +
#: telemetry); emulated link faults of the in-process simulation apply to these
CROSS_HOST_TOPICS = cross_host_inputs()


def initial_q(scenario: Scenario) -> np.ndarray:
    """Joint angles [rad] the arm starts in: ``start.q`` or the IK of the path start from the base start."""
    if scenario.q_start is not None:
        return np.array(scenario.q_start, dtype=float)
    from rt_arm import ik

    pp = scenario.params.plant
    p_shoulder = world_to_base(scenario.path.p(0.0), scenario.base_start, pp.mount_xy, pp.mount_yaw)
    return ik.nearest_position(p_shoulder, ik.Q_HOME)


def make_node(kind: str, clock: Clock, bus: Bus, scenario: Scenario) -> Node:
    """One node of ``kind`` (plant, arm, base) for ``scenario`` on ``clock`` and ``bus``."""
    if kind == "plant":
        from sim_plant.node import PlantNode

        return PlantNode(clock, bus, scenario, initial_q(scenario))
    if kind == "arm":
        from rt_arm.node import ArmNode

        return ArmNode(clock, bus, scenario)
    if kind == "base":
        from base_host.node import BaseNode

        return BaseNode(clock, bus, scenario)
    raise ValueError(f"unknown node kind {kind!r}; one of {', '.join(KINDS)}")
