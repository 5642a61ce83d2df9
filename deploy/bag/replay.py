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
  host's monotonic clock as the node's, but another subscriber: within the transit and scheduling differences of a
  real bus); the node's periodic ticks run where the recording shows their outputs (:func:`_paced`), the loops'
  phase taken from the stamps of its outputs (:func:`loop_start`). Outputs are paired by :func:`match_key` (a
  torque by the joint state it answers) or in order; compared: every field but the header's stamp and seq; health
  not compared (it holds execution times). The report gives per topic how many are identical, the per-message
  largest difference and the largest per field (docs/operations.md, "Recording and replaying the bus", for what
  it measured).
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
from common.topics import HEALTH, TABLE, TOPICS, subscriptions
from deploy.bag.read import Bag, BagError, Record

KINDS = ("plant", "arm", "base")
#: each node's fastest periodic task's output: a distributed replay takes the phase of the node's loops from it
PACE = {"plant": "plant/joint_state", "arm": "arm/gripper_ref", "base": "base/cmd_vel"}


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
    diffs: list[float] = field(default_factory=list)  #: per compared message: its largest numeric |difference|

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
               "distributed recording: every field but the header's stamp and seq; health not compared")
        out = [f"replay {self.kind}: {self.inputs} recorded inputs fed, up to t = {self.t_end:.3f} s ({how})"]
        if not self.exact:
            out.append("  paired: joint torques by the joint state they answer (js_seq), gripper references by the one "
                       "their step used (t_plant), the rest in order")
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
                q = sorted(r.diffs)
                s += (f"; per message |diff| p50 {q[len(q) // 2]:.3g}, p99 {q[int(0.99 * (len(q) - 1))]:.3g}; largest "
                      + ", ".join(f"{k} {v:.3g}" for k, v in worst))
            out.append(s)
        if self.first is None:
            out.append("0 divergences")
        else:
            out.append(f"{self.divergences} divergent messages; the first at {self.first.line()}")
        return out


class ReplayBus(Bus):
    """The replayed node's bus: recorded inputs go in through the wire decoder (:meth:`inject`); what the node
    publishes goes to :attr:`on_output` ``(topic, msg)``. It takes the recorded incarnation ``inc``."""

    def __init__(self, clock: VirtualClock, node: str, inc: int, on_output: Callable[[str, Message], None]) -> None:
        super().__init__(clock, node)
        self.inc = inc
        self.produced = 0
        self.on_output = on_output

    def inject(self, topic: str, data: bytes) -> None:
        self._receive_bytes(topic, data)

    def _send(self, topic: str, msg: Message) -> None:
        self.produced += 1
        self.on_output(topic, msg)


def match_key(topic: str, wire: dict[str, Any]) -> Any:
    """How a distributed replay pairs an output with a recorded one: a joint torque answering a joint state by the
    seq it answers (the real arm left some unanswered, late, that the replay answers), a gripper reference by the
    joint state its step used (``t_plant``: a step the real arm ran late saw a later one); None: in order."""
    if topic == "arm/joint_torque" and not wire.get("brake"):
        return wire.get("js_seq")
    if topic == "arm/gripper_ref":  # the stamp of the joint state its step used
        return wire.get("t_plant")
    return None


class Comparer:
    """The node's outputs against the recorded ones: in-process, topic by topic in order; distributed, paired by
    :func:`match_key` where it gives a key, else in order."""

    def __init__(self, expected: dict[str, list[Record]], exact: bool) -> None:
        self.exact = exact
        self.ignore = () if exact else ("stamp", "seq")
        self.topics = {t: TopicResult(t, len(rs), compare=exact or not t.endswith("/health"))
                       for t, rs in expected.items()}
        self._ordered: dict[str, list[Record]] = {}
        self._keyed: dict[tuple[str, Any], Record] = {}
        self._next: dict[str, int] = {}
        self._index = {}
        for t, rs in expected.items():
            for k, r in enumerate(rs):
                self._index[r.i] = k
                key = None if exact else match_key(t, _header(r.data))
                if key is None:
                    self._ordered.setdefault(t, []).append(r)
                else:
                    self._keyed[(t, key)] = r
        self.first: Divergence | None = None
        self.divergences = 0

    def __call__(self, topic: str, msg: Message) -> None:
        r = self.topics.get(topic)
        if r is None:
            r = self.topics[topic] = TopicResult(topic, 0)
        got = None if self.exact else to_wire(msg)
        key = None if self.exact else match_key(topic, got)  # type: ignore[arg-type]
        if key is None:
            k = self._next.get(topic, 0)
            recs = self._ordered.get(topic, [])
            rec = recs[k] if k < len(recs) else None
            if rec is not None:
                self._next[topic] = k + 1
        else:
            rec = self._keyed.pop((topic, key), None)
        if rec is None:
            r.extra += 1
            return
        r.compared += 1
        if not r.compare:
            return
        data = encode(msg)
        if data == rec.data:
            r.identical += 1
            r.diffs.append(0.0)
            return
        got = got if got is not None else to_wire(msg)
        want = msgpack.unpackb(rec.data, raw=False)
        diffs = list(_diff("", want, got, self.ignore))
        worst = 0.0
        for name, a, b in diffs:
            if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
                key = name.split("[")[0]
                d = abs(float(b) - float(a))
                r.max_diff[key] = max(r.max_diff.get(key, 0.0), d)
                worst = max(worst, d)
        r.diffs.append(worst)
        if not diffs:
            r.identical += 1
            return
        self.divergences += 1
        name, a, b = diffs[0]
        if self.first is None or rec.t < self.first.t:
            self.first = Divergence(rec.t, topic, self._index[rec.i], name, a, b)

    def finish(self) -> None:
        """Recorded outputs the replay never produced are divergences too."""
        left = [rec for (t, _k), rec in self._keyed.items()]
        for t, recs in self._ordered.items():
            left += recs[self._next.get(t, 0):]
        for rec in left:
            if not self.topics[rec.topic].compare:
                continue
            self.divergences += 1
            if self.first is None or rec.t < self.first.t:
                self.first = Divergence(rec.t, rec.topic, self._index[rec.i], "(missing)", "a message", "none")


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


def loop_start(stamps: list[float], period: float) -> float:
    """[s] When a wall-clock node's loops started (run_wall's t0), from the stamps of a task's messages with phase 0
    and this period (its health): each is t0 + n period + its lateness (>= 0), so t0 is the least of
    stamp - n period, n counted from the first stamp (robust to a first tick run late, or not recorded)."""
    s0 = stamps[0]
    return min(s - round((s - s0) / period) * period for s in stamps)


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
    else:  # run_wall's t0: the phase of the node's fastest periodic task, the second from its health
        def stamps(topic: str) -> list[float]:
            return [float(_header(r.data).get("stamp", r.t)) for r in expected.get(topic, mine)]

        t0 = loop_start(stamps(f"{kind}/health"), 1.0 / scenario.params.rates.health_hz)
        fast = PACE[kind]
        if fast in expected:
            T = 1.0 / getattr(scenario.params.rates, TOPICS[fast].rate)
            t_fast = loop_start(stamps(fast), T)
            t0 = t_fast - math.ceil((t_fast - t0) / T) * T
    clock = VirtualClock(t0)
    cmp = Comparer(expected, bag.exact)
    # the node's recorded outputs before each input (the order witness, see the module docstring); not those of
    # topics an emulated link delayed (recorded when delivered, not when published)
    delayed = bag.delayed
    seen = [m for m in mine if m.topic not in delayed]
    before: list[int] = []
    j = 0
    for r in inputs:
        while j < len(seen) and seen[j].i < r.i:
            j += 1
        before.append(j)
    pos = 0  # the next input to deliver
    wit = 0  # the node's outputs so far on the topics in ``seen``

    def on_output(topic: str, msg: Message) -> None:
        """Compare; then deliver the inputs that came back inside this publish (same event, right after it)."""
        nonlocal pos, wit
        cmp(topic, msg)
        if topic in delayed:
            return
        wit += 1
        k = wit
        ev = seen[k - 1].event if k <= len(seen) else -1
        while ev >= 0 and pos < len(inputs) and inputs[pos].event == ev and before[pos] == k:
            r = inputs[pos]
            pos += 1
            bus.inject(r.topic, r.data)

    bus = ReplayBus(clock, kind, inc if isinstance(inc, int) else 0, on_output)
    node = make_node(kind, clock, bus, scenario)
    start_virtual(clock, [node])
    end = bag.run_end
    end_i = end[0] if end is not None else None
    out_before_end = sum(1 for m in seen if m.i < end_i) if end_i is not None else len(seen)
    stopped = False

    def run_to(t: float, witnessed: int) -> None:
        if t > clock.now():
            clock.run_until(math.nextafter(t, -math.inf))
        while wit < witnessed and clock.next_time() == t:
            clock.run_next()
        if clock.t < t:
            clock.t = t

    def stop_node() -> None:
        nonlocal stopped
        stopped = True
        node.stop()

    if not bag.exact:
        _paced(clock, bus, node, inputs, mine, on_progress)
        cmp.finish()
        return ReplayResult(kind, False, len(inputs), cmp.topics, cmp.first, cmp.divergences, clock.now(),
                            changed or [])
    next_poll = t0
    while pos < len(inputs):
        here = pos
        r, b = inputs[pos], before[pos]
        if end is not None and r.i >= end[0] and not stopped:
            run_to(end[1], out_before_end)
            if wit < b:  # the node's final safe command came before this input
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


#: [s] a distributed replay runs a node's tick up to this much before its nominal time, where the recording shows
#: its output (a tick that publishes nothing waits in the queue for the next witnessed one)
LOOKAHEAD_S = 1.0


def is_answer(topic: str, wire: dict[str, Any]) -> bool:
    """Whether an output answers a message (the arm's joint torque answering a joint state), not a periodic tick."""
    return topic == "arm/joint_torque" and not wire.get("brake")


def _paced(clock: VirtualClock, bus: ReplayBus, node, inputs: list[Record], mine: list[Record],
           on_progress: Callable[[float], None] | None) -> None:
    """A distributed recording's replay: the inputs at their recorded receive times; the node's periodic ticks
    where the recording shows their outputs (before an input, the ticks run until the node has published as many
    tick outputs as it had in the recording before that input; at the input's time if their nominal one is later),
    not at their nominal times (the real node ran them late, early after an answer, or skipped them)."""
    ticks = [0]
    recorded_ticks: list[int] = []
    n, j = 0, 0
    for r in inputs:  # the node's tick outputs the recorder had received before each input
        while j < len(mine) and mine[j].i < r.i:
            n += not is_answer(mine[j].topic, _header(mine[j].data))
            j += 1
        recorded_ticks.append(n)
    total = n + sum(not is_answer(m.topic, _header(m.data)) for m in mine[j:])
    inner = bus.on_output  # wrapped here to count the node's ticks

    def counted(topic: str, msg: Message) -> None:
        if not is_answer(topic, to_wire(msg)):
            ticks[0] += 1
        inner(topic, msg)

    bus.on_output = counted

    def pull(want: int, t: float) -> None:
        while ticks[0] < want:
            nt = clock.next_time()
            if nt is None or nt > t + LOOKAHEAD_S:
                return
            clock.run_next(at=max(clock.t, min(nt, t)))

    next_poll = clock.now()
    for r, want in zip(inputs, recorded_ticks):
        pull(want, r.t)
        if clock.t < r.t:
            clock.t = r.t
        bus.inject(r.topic, r.data)
        if on_progress is not None and r.t >= next_poll:
            next_poll = r.t + 1.0
            on_progress(r.t)
    pull(total - 1, mine[-1].t)  # the last is the final safe command of stop()
    node.stop()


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

