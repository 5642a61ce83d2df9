"""The topic table (docs/design.md, "Bus: key expressions and messages"): for each topic its publisher, its
receivers, its nominal rate and whether it crosses the inter-host link of the two-host profile. One table; the
soak, the fault checks, the node factory, the secured profile's access control and the two-host profile derive
from it (and
``tests/common/test_topics.py`` checks it against what the nodes really publish and subscribe to).

Keys are after ``remanip/<robot>/``; message types are :data:`common.messages.TOPICS`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.params import Rates

NODES = ("plant", "arm", "base")  #: the control nodes
TELEMETRY = "telemetry"  #: the telemetry bridge: a receiver, never a controller
#: the two-host profile: which host each process runs on (the arm's servo I/O is local to the rt host)
HOST = {"plant": "rt", "arm": "rt", "base": "linux", TELEMETRY: "linux"}


@dataclass(frozen=True)
class Topic:
    """One row of the table."""

    key: str  #: after ``remanip/<robot>/``
    publisher: str  #: the node that publishes it
    receivers: tuple[str, ...]  #: the control nodes that subscribe to it
    rate: str  #: the :class:`common.params.Rates` field that sets its rate
    telemetry: bool = True  #: the telemetry bridge receives it too
    switch: str | None = None  #: ``section.field`` of the scenario that must be on for it to be published

    def in_use(self, params) -> bool:
        """Whether a run with these :class:`common.params.Params` publishes the topic (its switch on, or none)."""
        if self.switch is None:
            return True
        section, name = self.switch.split(".")
        return bool(getattr(getattr(params, section), name))

    @property
    def nominal_hz(self) -> float:
        """[Hz] the rate with the default parameters (a scenario may set another)."""
        return getattr(Rates(), self.rate)

    @property
    def all_receivers(self) -> tuple[str, ...]:
        """The control nodes, then the telemetry bridge where it receives the topic."""
        return self.receivers + ((TELEMETRY,) if self.telemetry else ())

    @property
    def crosses_hosts(self) -> bool:
        """Whether some receiver (the telemetry bridge included) is on the other host in the two-host profile."""
        return any(HOST[r] != HOST[self.publisher] for r in self.all_receivers)

    @property
    def crosses_to_a_node(self) -> bool:
        """Whether a control node receives it over the inter-host link (the control loop's cross-host inputs)."""
        return any(HOST[r] != HOST[self.publisher] for r in self.receivers)


#: the data topics, in :data:`common.messages.TOPICS` order
TABLE: tuple[Topic, ...] = (
    Topic("plant/joint_state", "plant", ("arm",), "plant_hz", telemetry=False),
    Topic("arm/joint_torque", "arm", ("plant",), "pid_hz", telemetry=False),
    Topic("plant/odom", "plant", ("arm", "base"), "odom_hz"),
    Topic("plant/scan", "plant", ("base",), "scan_hz"),
    Topic("arm/gripper_ref", "arm", ("base",), "cart_hz"),
    Topic("base/cmd_vel", "base", ("plant",), "base_hz"),
    Topic("base/pose_est", "base", ("arm",), "odom_hz", switch="localisation.landmarks"),
    Topic("plant/truth", "plant", (), "truth_hz"),
)
TOPICS: dict[str, Topic] = {t.key: t for t in TABLE}
#: ``<node>/health`` of every process: received by the telemetry bridge (and any observer: launcher, soak, probe)
HEALTH: tuple[Topic, ...] = tuple(Topic(f"{n}/health", n, (), "health_hz", telemetry=n != TELEMETRY)
                                  for n in (*NODES, TELEMETRY))


def in_use(topic: str, params) -> bool:
    """Whether a run with these :class:`common.params.Params` publishes ``topic`` (a data topic whose switch is
    on or that has none, or any ``<node>/health``); raises KeyError for a key in neither table."""
    if topic in TOPICS:
        return TOPICS[topic].in_use(params)
    if topic in {h.key for h in HEALTH}:
        return True
    raise KeyError(topic)


def receivers(topic: str) -> tuple[str, ...]:
    """The control nodes that receive ``topic``."""
    return TOPICS[topic].receivers


def subscriptions(node: str) -> tuple[str, ...]:
    """The data topics ``node`` (a control node, or the telemetry bridge) receives, in table order."""
    return tuple(t.key for t in TABLE if node in t.all_receivers)


def cross_host_inputs() -> tuple[str, ...]:
    """The topics a control node receives from the other host in the two-host profile."""
    return tuple(t.key for t in TABLE if t.crosses_to_a_node)


def hosted(host: str) -> tuple[str, ...]:
    """The processes of ``host`` (``rt`` or ``linux``) in the two-host profile."""
    return tuple(n for n, h in HOST.items() if h == host)
