"""Bus introspection against a running system: what is on the bus, at what rate, and how the nodes' loops do.

- :func:`topic_list`: the key expressions seen under ``remanip/<robot>/`` for a while (every message
  counted, by topic), and the nodes whose liveliness tokens are up.
- :func:`topic_hz`: the arrival rate of one topic, decoded and validated by the project's codec on the
  way in (common.bus rules: a refused message is a counted drop, not a sample).
- :func:`topic_echo`: the decoded messages of one topic, as their wire maps (common.messages.to_wire).
- :class:`HealthTable`: the latest Health of every node, with each task's rate measured between two
  health messages (the task's tick count over the sender's clock), lateness and execution p99, overruns,
  skipped ticks and the node's drop counters; :func:`render` turns it into a rich table.

Every function joins with its own Zenoh session (a peer that listens on nothing and connects to the
system's ports, :mod:`deploy.run.runfile`) and leaves with it closed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.clock import WallClock
from common.messages import Health, Message, decode, message_type, to_wire
from common.zenoh_bus import ZenohBus
from deploy.run.process import BusOptions

LINK_SUFFIXES = ("sent", "received", "missed")  #: counters of common.bus.link_counts (not drops)


def _open(bus: BusOptions, what: str) -> ZenohBus:
    import os

    return bus.open(WallClock(), f"{what}-{os.getpid()}")


def topic_list(bus: BusOptions, duration: float) -> tuple[dict[str, int], set[str]]:
    """Messages seen per topic over ``duration`` [s], and the live nodes (liveliness) at the end."""
    counts: dict[str, int] = {}
    lock = threading.Lock()
    zb = _open(bus, "topic")
    prefix = f"remanip/{bus.robot}/"
    try:
        def on(sample) -> None:
            key = str(sample.key_expr)
            with lock:
                counts[key[len(prefix):]] = counts.get(key[len(prefix):], 0) + 1

        sub = zb.session.declare_subscriber(prefix + "**", on)
        try:
            time.sleep(duration)
        finally:
            sub.undeclare()  # before the session closes: its callback thread would keep the process alive
        alive = zb.alive_nodes() - {zb.node}
    finally:
        zb.close()
    return dict(sorted(counts.items())), alive


@dataclass
class Rate:
    """Arrivals of one topic: ``n`` messages, rate [Hz] first to last arrival, gaps [s]."""

    topic: str
    n: int
    window_s: float
    hz: float | None
    gap_p50: float | None = None
    gap_p99: float | None = None
    gap_max: float | None = None
    drops: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        if self.hz is None:
            return f"{self.topic}: {self.n} message(s) in {self.window_s:.1f} s: no rate"
        d = "".join(f", dropped {k} {v}" for k, v in sorted(self.drops.items()))
        return (f"{self.topic}: {self.hz:.1f} Hz over {self.window_s:.2f} s ({self.n} messages; gaps p50 "
                f"{1e3 * self.gap_p50:.2f} ms, p99 {1e3 * self.gap_p99:.2f} ms, max {1e3 * self.gap_max:.2f} ms{d})")


def rate_of(topic: str, arrivals: list[float]) -> Rate:
    """The rate of arrival times [s]: (n - 1) over the first-to-last span, and the gap quantiles."""
    a = np.asarray(arrivals, dtype=float)
    if len(a) < 2 or a[-1] <= a[0]:
        return Rate(topic, len(a), 0.0, None)
    g = np.diff(a)
    return Rate(topic, len(a), float(a[-1] - a[0]), (len(a) - 1) / float(a[-1] - a[0]), float(np.median(g)),
                float(np.quantile(g, 0.99)), float(g.max()))


def topic_hz(bus: BusOptions, topic: str, duration: float) -> Rate:
    """Arrival rate of ``topic`` over ``duration`` [s] (raises KeyError for an unknown topic)."""
    message_type(topic)
    arrivals: list[float] = []
    zb = _open(bus, "hz")
    try:
        zb.subscribe(topic, lambda _m: arrivals.append(time.monotonic()))
        time.sleep(duration)
        drops = {r: n for (t, r), n in zb.drops.items() if t == topic}
    finally:
        zb.close()
    r = rate_of(topic, list(arrivals))
    r.drops = drops
    return r


def topic_echo(bus: BusOptions, topic: str, on_message: Callable[[dict], None], duration: float | None,
               count: int | None, stop: threading.Event | None = None) -> int:
    """Call ``on_message`` with the wire map of each decoded message of ``topic`` until ``duration`` [s] passes,
    ``count`` messages were seen or ``stop`` is set; returns how many were seen."""
    message_type(topic)
    stop = stop or threading.Event()
    seen = [0]

    def on(m: Message) -> None:
        if count is not None and seen[0] >= count:
            return
        seen[0] += 1
        on_message(to_wire(m))
        if count is not None and seen[0] >= count:
            stop.set()

    zb = _open(bus, "echo")
    try:
        zb.subscribe(topic, on)
        stop.wait(duration)
    finally:
        zb.close()
    return seen[0]


@dataclass
class NodeRow:
    node: str
    alive: bool
    age_s: float | None  #: [s] since its last health message
    tasks: dict[str, dict]  #: task -> rate [Hz], late_p99 [s], exec_p99 [s], overruns, skipped
    drops: dict[str, int]  #: "<topic>:<reason>" -> n (missed included)


class HealthTable:
    """The latest two Health messages of every node of ``robot`` (``<node>/health``), from a bus of our own."""

    def __init__(self, bus: BusOptions) -> None:
        self.robot = bus.robot
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, Health]] = {}
        self._prev: dict[str, Health] = {}
        self.bus = _open(bus, "top")
        # undeclared in close(): a live subscriber's callback thread would keep the process from exiting
        self._sub = self.bus.session.declare_subscriber(f"remanip/{bus.robot}/*/health", self._on)

    def _on(self, sample) -> None:
        try:
            m = decode(Health, sample.payload.to_bytes())
        except Exception:  # a malformed health message: not shown (the nodes count their own drops)
            return
        with self._lock:
            if m.node in self._last:
                self._prev[m.node] = self._last[m.node][1]
            self._last[m.node] = (time.monotonic(), m)

    def wait(self, nodes: int, timeout: float) -> bool:
        """Wait until ``nodes`` nodes have sent two health messages each (rates need two); returns whether so."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if len(self._prev) >= nodes:
                    return True
            time.sleep(0.05)
        return False

    def rows(self) -> list[NodeRow]:
        alive = self.bus.alive_nodes()
        now = time.monotonic()
        with self._lock:
            last, prev = dict(self._last), dict(self._prev)
        out = []
        for node in sorted(set(last) | {a for a in alive if not a.startswith(("top-", "launcher"))}):
            if node not in last:
                out.append(NodeRow(node, node in alive, None, {}, {}))
                continue
            t_rx, m = last[node]
            p = prev.get(node)
            tasks = {}
            for name, st in m.tasks.items():
                if not isinstance(st, dict) or "n" not in st:
                    continue
                rate = None  # ticks (or messages, for a triggered task) per second of the sender's clock
                if p is not None and isinstance(p.tasks.get(name), dict) and m.stamp > p.stamp:
                    rate = (st["n"] - p.tasks[name].get("n", 0)) / (m.stamp - p.stamp)
                period = None if st.get("trigger") else st.get("period")  # a triggered task has no nominal rate
                if "period" not in st:  # a histogram pseudo-task (the plant's loop_latency): an interval measured
                    tasks[name] = {"interval": True, "n": st["n"], "p50": st.get("p50"), "p99": st.get("p99"),
                                   "max": st.get("max")}
                    continue
                triggered = bool(st.get("trigger"))  # run by messages: no deadline, so no lateness and no budget
                tasks[name] = {"rate": rate, "period": period, "late_p99": None if triggered else st.get("late_p99"),
                               "exec_p99": st.get("exec_p99"), "overruns": st.get("overruns", 0),
                               "skipped": st.get("skipped", 0), "n": st["n"],
                               "budget": None if triggered else st.get("period")}
            drops = {k: v for k, v in m.counters.items() if ":" in k and isinstance(v, int) and v
                     and k.rsplit(":", 1)[1] not in ("sent", "received")}
            out.append(NodeRow(node, node in alive, now - t_rx, tasks, drops))
        return out

    def close(self) -> None:
        self._sub.undeclare()
        self.bus.close()


RATE_TOLERANCE = 0.05  #: [-] a measured rate more than this fraction under its target is out of bounds
#: column -> what it is: the legend under ``remanip top``'s table and its --help
COLUMNS = {
    "alive": "the node's liveliness token is up (in brackets: the age of its last health message when over 3 s)",
    "rate": "ticks per second of the sender's clock between its last two health messages (target: 1 / period; "
            "-: a task run by messages has none)",
    "lateness p99": "start minus deadline, 99th percentile since the node started (bound: one period)",
    "execution p99": "time in the task's body, 99th percentile (bound: one period)",
    "overruns": "ticks late or longer than a period, and their share of all ticks (remanip soak judges them)",
    "skipped": "deadlines dropped because the task fell more than a period behind",
    "drops": "messages refused or missed, by topic:reason (bound: none)",
}
HEALTH_OLD_S = 3.0  #: [s] a node's last health older than this is shown beside "alive" (health comes at 1 Hz)
MARK = "!"  #: after a figure out of its bounds (also red): visible without colour


def _bounds(st: dict) -> dict[str, float | None]:
    """The bounds of a task's figures, from its own period: the rate's target 1 / period [Hz], and one period [s]
    for the lateness and execution p99 (a tick later or longer than that is an overrun, common.stats.TaskStats).
    The soak judges plant/step against tighter targets (docs/performance.md, ``remanip soak``)."""
    budget = st.get("budget")
    return {"rate": 1.0 / st["period"] if st.get("period") else None, "late_p99": budget, "exec_p99": budget}


def _cell(value: str, bound: str | None, bad: bool):
    from rich.text import Text

    t = Text(value + (MARK if bad else ""), style="bold red" if bad else "")
    if bound:
        t.append(f" ({bound})", style="dim")
    return t


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.3g}" if v >= 0.01 else f"{1e3 * v:.2f}"


def render(rows: list[NodeRow], title: str):
    """Rich tables of :meth:`HealthTable.rows`: the loops (one line per task, each figure beside its bound in
    brackets, out of bounds in red and marked :data:`MARK`, the node's drops on its first line), the intervals the
    nodes measure (the plant's loop latency, the gaps between torques), and the legend (:data:`COLUMNS`)."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    t = Table(title=Text(title), title_justify="left", caption_justify="left")
    for col, just in (("node", "left"), ("alive", "left"), ("task", "left"), ("rate [Hz]\n(target)", "right"),
                      ("lateness p99\n[ms] (bound)", "right"), ("execution p99\n[ms] (bound)", "right"),
                      ("overruns\n(share)", "right"), ("skipped", "right"), ("drops", "left")):
        t.add_column(Text(col), justify=just, no_wrap=col != "drops")  # Text: "[ms]" is a unit, not rich markup
    intervals = Table(title=Text("intervals the nodes measure [ms]"), title_justify="left")
    for col in ("node", "interval", "samples", "p50", "p99", "max"):
        intervals.add_column(Text(col), justify="left" if col in ("node", "interval") else "right")
    for r in rows:
        alive = Text("yes") if r.alive else Text("NO" + MARK, style="bold red")
        if r.age_s is not None and r.age_s > HEALTH_OLD_S:
            alive.append(f" ({r.age_s:.0f} s)", style="red")
        drops = Text(", ".join(f"{k} {v}" for k, v in sorted(r.drops.items())) or "0",
                     style="yellow" if r.drops else "")
        loops = {n: st for n, st in r.tasks.items() if not st.get("interval")}
        for name, st in sorted(r.tasks.items()):
            if st.get("interval"):
                intervals.add_row(r.node, name, str(st["n"]), _ms(st["p50"]), _ms(st["p99"]), _ms(st["max"]))
        if not loops:
            t.add_row(r.node, alive, "(no health yet)", "", "", "", "", "", drops)
            continue
        for i, (name, st) in enumerate(sorted(loops.items())):
            b = _bounds(st)
            rate = st["rate"]
            rate_cell = _cell("-" if rate is None else f"{rate:.1f}",
                              f"{b['rate']:.0f}" if b["rate"] else "-",
                              rate is not None and b["rate"] is not None and rate < (1 - RATE_TOLERANCE) * b["rate"])
            cells = []
            for key in ("late_p99", "exec_p99"):
                v, lim = st[key], b[key]
                cells.append(_cell(_ms(v), f"<={_ms(lim)}" if lim else None,
                                   v is not None and lim is not None and v > lim))
            n = st.get("n") or 0
            share = st["overruns"] / n if n else None
            over = _cell(f"{st['overruns']}" + (f" = {100 * share:.2f} %" if share is not None else ""), None,
                         False)
            t.add_row(r.node if i == 0 else "", alive if i == 0 else "", name, rate_cell, *cells, over,
                      str(st["skipped"]), drops if i == 0 else "")
    t.caption = "; ".join(f"{k}: {v}" for k, v in COLUMNS.items()) + f". Out of bounds: red, marked {MARK}."
    return Group(t, intervals) if intervals.row_count else t


# ---------------------------------------------------------------- topic echo, readable

#: field -> unit of the message fields (common.messages; per element for the mixed vectors), for ``topic echo``
FIELD_UNITS: dict[str, str | tuple[str, ...]] = {
    "q": "rad", "dq": "rad/s", "tau": "N m", "x": "m", "y": "m", "theta": "rad", "vx": "m/s", "vy": "m/s",
    "omega": "rad/s", "angle_min": "rad", "angle_step": "rad", "ranges": "m", "range_max": "m", "r_dg": "m",
    "r_g": "m", "r_b": "m", "s": "-", "C": "-", "t_plant": "s", "odom_x": "m", "odom_y": "m", "odom_theta": "rad",
    "std_x": "m", "std_y": "m", "std_theta": "rad", "t": "s", "base": ("m", "m", "rad"), "v_b": "m/s",
    "clearance": "m", "cmd_age": "s", "t_odom": "s",
}
#: [decimals] by unit in ``topic echo`` (a time on a clock to the ms; deploy.report.table.PRECISION otherwise)
ECHO_DECIMALS = {"s": 3, "N m": 2}
LONG_VECTOR = 8  #: a vector longer than this is shown as its count, min, median and max
HEADER_KEYS = ("v", "seq", "stamp", "sender", "inc")  #: the wire header (common.messages.HEADER and the version)


def _decimals(unit: str) -> int:
    from deploy.report.table import PRECISION

    return ECHO_DECIMALS.get(unit, PRECISION.get(unit, 3))


def _number(v: object, unit: str) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{_decimals(unit)}f}" if unit else f"{v:.4g}"
    return str(v)


def _value(key: str, v: object, width: int) -> list[str]:
    """The line(s) of one field: ``key`` padded to ``width``, the value at its unit's precision, the unit."""
    unit = FIELD_UNITS.get(key, "")
    pad = f"  {key:<{width}}  "
    if isinstance(v, dict):  # Health tasks and counters: one line each, in their own units
        if not v:
            return [pad + "(none)"]
        w = max(len(str(k)) for k in v)
        return [pad.rstrip()] + ["  " + line for k, sub in v.items() for line in _value(str(k), sub, w)]
    if isinstance(v, list):
        nums = [x for x in v if isinstance(x, (int, float)) and not isinstance(x, bool)]
        units = unit if isinstance(unit, tuple) else (unit,) * len(v)
        if len(v) > LONG_VECTOR and len(nums) == len(v):
            a = np.asarray(nums, dtype=float)
            u = units[0]
            return [pad + f"{len(v)} values: min {_number(float(a.min()), u)}, median "
                    f"{_number(float(np.median(a)), u)}, max {_number(float(a.max()), u)} {u}".rstrip()]
        if isinstance(unit, tuple):
            return [pad + "[" + ", ".join(f"{_number(x, u)} {u}" for x, u in zip(v, units)) + "]"]
        return [(pad + "[" + ", ".join(_number(x, unit) for x in v) + "]" + (f" {unit}" if unit else "")).rstrip()]
    if key.startswith(("late", "exec", "period")) or key in ("p50", "p99", "p999", "max", "mean"):
        return [pad + f"{1e3 * v:.3f} ms"] if isinstance(v, float) else [pad + str(v)]
    return [(pad + _number(v, unit if isinstance(unit, str) else "") + (f" {unit}" if unit and unit != "-" else
                                                                          "")).rstrip()]


def echo_block(topic: str, wire: dict, t0: float | None, since: str) -> str:
    """One message of ``topic`` (its wire map, common.messages.to_wire) as a block a person reads: a head line with
    its sequence number, sender and stamp as seconds since ``t0`` (on the sender's clock; ``since`` says what t0
    is), then one aligned line per field at the precision of its unit."""
    stamp = wire.get("stamp")
    when = f"{stamp - t0:.3f} s {since}" if isinstance(stamp, float) and t0 is not None else f"stamp {stamp}"
    head = f"{topic} #{wire.get('seq')} from {wire.get('sender')} at {when}"
    fields = {k: v for k, v in wire.items() if k not in HEADER_KEYS}
    if isinstance(fields.get("tasks"), dict):  # Health: the raw histogram bins are for machines (--json)
        fields["tasks"] = {n: {k: v for k, v in st.items() if not k.endswith("hist")} if isinstance(st, dict) else st
                           for n, st in fields["tasks"].items()}
    width = max((len(k) for k in fields), default=0)
    return "\n".join([head] + [line for k, v in fields.items() for line in _value(k, v, width)])
