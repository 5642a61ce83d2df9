"""One node re-run on its recorded inputs, its outputs compared message by message (``remanip replay DIR --node``).

The node is built as every run builds it (:func:`deploy.factory.make_node`), on a :class:`ReplayBus` and a
virtual clock. The recorded messages of the topics it receives (``common.topics.subscriptions``) are delivered
to it at their recorded receive times, through the wire decoder, as a Zenoh bus delivers them; its periodic
tasks run on the virtual clock between them. What it publishes is encoded and compared with what the node
published in the recording, per topic in order (the k-th replayed joint torque against the k-th recorded one).

The order at equal times. In one process, an input and a tick of the node can fall on the same instant (the
plant's 1 kHz step and the arm's 65 Hz step meet every second). The recording says which came first when the
tick published something: before delivering a recorded input, the node's events due at that same instant run
while it has published fewer messages than it had, in the recording, before that input (the recorder hears
every message first, before any node answers it, so the file's order is the order things happened).

What "identical" means:

- **in-process** recordings (``remanip simulate``, virtual clock): every output byte for byte, header included
  (the replayed bus takes the recorded incarnation): 0 divergences, or the code or the parameters changed;
- **distributed** recordings (``remanip run``): the inputs arrive at the recorder's receive times (the same
  host's monotonic clock as the node's, but another process: within the transit and scheduling differences of a
  real bus), the node's ticks run at its nominal period from its first health message's stamp, not at the
  moments the real process woke. Compared: every field but the header's stamp; health not compared (it holds
  execution times). The report gives the first divergence, how many messages differ and the largest difference
  per field (docs/operations.md, "Replaying a distributed recording", for what it measured).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack

from common.bus import Bus
from common.clock import VirtualClock
from common.messages import Message, encode, to_wire
from common.node import start_virtual
from common.topics import HEALTH, TABLE, subscriptions
from deploy.bag.read import Bag, BagError, Record

KINDS = ("plant", "arm", "base")


def inputs_of(kind: str) -> tuple[str, ...]:
    """The topics node ``kind`` receives (the topic table)."""
    return tuple(t for t in subscriptions(kind))


def outputs_of(kind: str) -> tuple[str, ...]:
    """The topics node ``kind`` publishes: its rows of the topic table and its health."""
    return tuple(t.key for t in TABLE if t.publisher == kind) + tuple(h.key for h in HEALTH if h.publisher == kind)


@dataclass
class Divergence:
    """The first difference of one output message: recorded time ``t`` [s], topic, the k-th message of that topic
    (``index``, 0-based), the ``field`` (``tau[2]``, ``counters.reseed``, ``(missing)``) and both values."""

    t: float
    topic: str
    index: int
    field: str
    recorded: Any
    replayed: Any

    def line(self) -> str:
        return (f"t = {self.t:.6f} s: {self.topic} message {self.index + 1}, field {self.field}: recorded "
                f"{_show(self.recorded)}, replayed {_show(self.replayed)}")


def _show(v: Any) -> str:
    return repr(v) if not isinstance(v, float) else f"{v!r}"


@dataclass
class TopicResult:
    topic: str
    recorded: int = 0
    compared: int = 0
    identical: int = 0
    extra: int = 0  #: replayed beyond the recorded ones (not compared)
    compare: bool = True  #: False: not compared (health of a distributed recording)
    max_diff: dict[str, float] = field(default_factory=dict)  #: field -> largest |replayed - recorded|

    @property
    def missing(self) -> int:
        return self.recorded - self.compared if self.compare else 0


@dataclass
class ReplayResult:
    kind: str
    exact: bool  #: an in-process recording: bit-identical expected
    inputs: int
    topics: dict[str, TopicResult]
    first: Divergence | None = None
    divergences: int = 0  #: output messages that differ (missing ones included)
    t_end: float = 0.0
    changed: list[str] = field(default_factory=list)  #: what was changed (--set, --scenario), for the report

    def lines(self) -> list[str]:
        how = ("in-process recording: every output byte for byte" if self.exact else
               "distributed recording: every field but the stamp; health not compared")
        out = [f"replay {self.kind}: {self.inputs} recorded inputs fed, up to t = {self.t_end:.3f} s ({how})"]
        if self.changed:
            out.append("  changed: " + ", ".join(self.changed))
        for r in self.topics.values():
            if not r.compare:
                out.append(f"  {r.topic:22s} {r.recorded:7d} recorded, not compared (execution times)")
                continue
            s = f"  {r.topic:22s} {r.recorded:7d} recorded, {r.compared:7d} compared, {r.identical:7d} identical"
            if r.missing:
                s += f", {r.missing} not replayed"
            if r.extra:
                s += f", {r.extra} more replayed"
            if r.max_diff and not self.exact:
                worst = sorted(r.max_diff.items(), key=lambda kv: -kv[1])[:3]
                s += "; largest |diff| " + ", ".join(f"{k} {v:.3g}" for k, v in worst)
            out.append(s)
        if self.first is None:
            out.append("0 divergences")
        else:
            out.append(f"{self.divergences} divergent messages; the first at {self.first.line()}")
        return out


class ReplayBus(Bus):
    """The replayed node's bus: recorded inputs go in through the wire decoder (:meth:`inject`); what the node
    publishes goes to ``on_output(topic, msg)``. It takes the recorded incarnation ``inc``."""

    def __init__(self, clock: VirtualClock, node: str, inc: int, on_output: Callable[[str, Message], None]) -> None:
        super().__init__(clock, node)
        self.inc = inc
        self.produced = 0
        self._on_output = on_output

    def inject(self, topic: str, data: bytes) -> None:
        self._receive_bytes(topic, data)

    def _send(self, topic: str, msg: Message) -> None:
        self.produced += 1
        self._on_output(topic, msg)


class Comparer:
    """The node's outputs against the recorded ones, topic by topic in order."""

    def __init__(self, expected: dict[str, list[Record]], exact: bool, clock: VirtualClock) -> None:
        self.expected = expected
        self.exact = exact
        self.clock = clock
        self.topics = {t: TopicResult(t, len(rs), compare=exact or not t.endswith("/health"))
                       for t, rs in expected.items()}
        self.first: Divergence | None = None
        self.divergences = 0

    def __call__(self, topic: str, msg: Message) -> None:
        r = self.topics.get(topic)
        if r is None:
            r = self.topics[topic] = TopicResult(topic, 0)
        k = r.compared
        recs = self.expected.get(topic, [])
        if k >= len(recs):
            r.extra += 1
            return
        r.compared += 1
        if not r.compare:
            return
        rec = recs[k]
        data = encode(msg)
        if data == rec.data:
            r.identical += 1
            return
        got = to_wire(msg)
        want = msgpack.unpackb(rec.data, raw=False)
        diffs = list(_diff("", want, got, () if self.exact else ("stamp",)))
        if not diffs:
            r.identical += 1
            return
        for name, a, b in diffs:
            if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
                key = name.split("[")[0]
                r.max_diff[key] = max(r.max_diff.get(key, 0.0), abs(float(b) - float(a)))
        self.divergences += 1
        name, a, b = diffs[0]
        if self.first is None or rec.t < self.first.t:
            self.first = Divergence(rec.t, topic, k, name, a, b)

    def finish(self) -> None:
        """Recorded outputs the replay never produced are divergences too."""
        for topic, r in self.topics.items():
            if r.compare and r.missing:
                self.divergences += r.missing
                rec = self.expected[topic][r.compared]
                if self.first is None or rec.t < self.first.t:
                    self.first = Divergence(rec.t, topic, r.compared, "(missing)", "a message", "none")


def _diff(where: str, a: Any, b: Any, ignore: tuple[str, ...]):
    """(field, recorded, replayed) for every leaf where ``a`` and ``b`` differ, in ``a``'s order."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in [*a, *(k for k in b if k not in a)]:
            if not where and k in ignore:
                continue
            name = f"{where}.{k}" if where else str(k)
            if k not in a or k not in b:
                yield name, a.get(k, "(absent)"), b.get(k, "(absent)")
            else:
                yield from _diff(name, a[k], b[k], ignore)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            yield from _diff(f"{where}[{i}]", x, y, ignore)
    elif type(a) is not type(b) or a != b:
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            return
        yield where, a, b


def _header(data: bytes) -> dict[str, Any]:
    try:
        d = msgpack.unpackb(data, raw=False)
    except Exception:  # noqa: BLE001 - an unreadable message: no header
        return {}
    return d if isinstance(d, dict) else {}


def replay(bag: Bag, kind: str, scenario, changed: list[str] | None = None,
           on_progress: Callable[[float], None] | None = None) -> ReplayResult:
    """Re-run node ``kind`` of ``scenario`` on the inputs recorded in ``bag``; raises BagError when the
    recording has no inputs or no outputs of it."""
    from deploy.factory import make_node

    if kind not in KINDS:
        raise BagError(f"--node must be one of {', '.join(KINDS)}, got {kind!r}")
    ins, outs = set(inputs_of(kind)), set(outputs_of(kind))
    inputs = [r for r in bag.records if r.topic in ins]
    mine = [r for r in bag.records if r.topic in outs and r.sender == kind]
    if not inputs:
        raise BagError(f"{bag.path}: no inputs of the {kind} ({', '.join(sorted(ins))}) in the recording")
    if not mine:
        raise BagError(f"{bag.path}: no messages of the {kind} in the recording: nothing to compare with")
    expected: dict[str, list[Record]] = {t: [] for t in outputs_of(kind)}
    for r in mine:
        expected[r.topic].append(r)
    expected = {t: rs for t, rs in expected.items() if rs}
    inc = _header(mine[0].data).get("inc", 0)
    if bag.exact:
        t0 = 0.0
    else:  # the node's loops started at run_wall's t0: its first health message's stamp (health has phase 0)
        health = expected.get(f"{kind}/health")
        t0 = float(_header((health or mine)[0].data).get("stamp", mine[0].t))
    clock = VirtualClock(t0)
    cmp = Comparer(expected, bag.exact, clock)
    # the node's recorded outputs before each input (the order witness, see the module docstring)
    before: list[int] = []
    j = 0
    for r in inputs:
        while j < len(mine) and mine[j].i < r.i:
            j += 1
        before.append(j)
    pos = 0  # the next input to deliver

    def on_output(topic: str, msg: Message) -> None:
        """Compare; then deliver the inputs that came back inside this publish (same event, right after it)."""
        nonlocal pos
        cmp(topic, msg)
        k = bus.produced
        ev = mine[k - 1].event if k <= len(mine) else -1
        while ev >= 0 and pos < len(inputs) and inputs[pos].event == ev and before[pos] == k:
            r = inputs[pos]
            pos += 1
            bus.inject(r.topic, r.data)

    bus = ReplayBus(clock, kind, inc if isinstance(inc, int) else 0, on_output)
    node = make_node(kind, clock, bus, scenario)
    start_virtual(clock, [node])
    end = bag.run_end
    end_i = end[0] if end is not None else None
    out_before_end = sum(1 for m in mine if m.i < end_i) if end_i is not None else len(mine)
    stopped = False

    def run_to(t: float, witnessed: int) -> None:
        if t > clock.now():
            clock.run_until(math.nextafter(t, -math.inf))
        while bus.produced < witnessed and clock.next_time() == t:
            clock.run_next()
        if clock.t < t:
            clock.t = t

    def stop_node() -> None:
        nonlocal stopped
        stopped = True
        node.stop()

    next_poll = t0
    while pos < len(inputs):
        here = pos
        r, b = inputs[pos], before[pos]
        if end is not None and r.i >= end[0] and not stopped:
            run_to(end[1], out_before_end)
            if bus.produced < b:  # the node's final safe command came before this input
                stop_node()
        elif not stopped:
            run_to(r.t, b)
        if pos != here:  # delivered meanwhile, inside a publish of the node's (on_output)
            continue
        pos += 1
        bus.inject(r.topic, r.data)
        if on_progress is not None and r.t >= next_poll:
            next_poll = r.t + 1.0
            on_progress(r.t)
    if not stopped:
        run_to(end[1] if end is not None else mine[-1].t, out_before_end)
        if bus.produced < len(mine):
            stop_node()
    cmp.finish()
    return ReplayResult(kind, bag.exact, len(inputs), cmp.topics, cmp.first, cmp.divergences, clock.now(),
                        changed or [])


def scenario_for(bag: Bag, scenario_file: str | None = None, sets: list[str] | None = None):
    """The scenario to replay with: the recorded one (or ``scenario_file``: a shipped name or a file), with
    ``sets`` applied (``section.field=value``, value as JSON, else a string; ``seed=3``); returns (scenario,
    what changed). Raises ScenarioError / BagError with the key at fault."""
    import json

    from common.scenario import SECTIONS, from_dict
    from deploy.telemetry.recording import scenario_to_dict

    changed: list[str] = []
    if scenario_file is not None:
        from deploy.scenarios import resolve

        d = scenario_to_dict(resolve(scenario_file))
        changed.append(f"scenario {scenario_file}")
    else:
        d = bag.scenario
    for s in sets or []:
        key, eq, text = s.partition("=")
        if not eq or not key:
            raise BagError(f"--set {s!r}: expected KEY=VALUE, e.g. arm.kp=[15000,16000,5300,1100,960,1100]")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        section, dot, name = key.partition(".")
        if dot:
            if section not in SECTIONS:
                raise BagError(f"--set {key}: no section {section!r} (sections: {', '.join(SECTIONS)})")
            d.setdefault(section, {})[name] = value
        else:
            d[key] = value
        changed.append(f"{key} = {text}")
    return from_dict(d, name=d.get("name", "scenario"), src="replay"), changed

