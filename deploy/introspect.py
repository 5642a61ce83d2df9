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
                tasks[name] = {"rate": rate, "period": period, "late_p99": st.get("late_p99"),
                               "exec_p99": st.get("exec_p99"), "overruns": st.get("overruns", 0),
                               "skipped": st.get("skipped", 0)}
            drops = {k: v for k, v in m.counters.items() if ":" in k and isinstance(v, int) and v
                     and k.rsplit(":", 1)[1] not in ("sent", "received")}
            out.append(NodeRow(node, node in alive, now - t_rx, tasks, drops))
        return out

    def close(self) -> None:
        self._sub.undeclare()
        self.bus.close()


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.3g}"


def render(rows: list[NodeRow], title: str):
    """A rich Table of :meth:`HealthTable.rows`: one line per task, the node's drops on its first line."""
    from rich.table import Table
    from rich.text import Text

    t = Table(title=title, title_justify="left")
    for col, just in (("node", "left"), ("alive", "left"), ("task", "left"), ("rate [Hz]", "right"),
                      ("late p99 [ms]", "right"), ("exec p99 [ms]", "right"), ("overruns", "right"),
                      ("skipped", "right"), ("drops", "left")):
        t.add_column(Text(col), justify=just)  # Text: "[ms]" is a unit, not rich markup
    for r in rows:
        alive = "yes" if r.alive else "[red]NO[/red]"
        if r.age_s is not None and r.age_s > 3.0:
            alive += f" (health {r.age_s:.0f} s old)"
        drops = ", ".join(f"{k} {v}" for k, v in sorted(r.drops.items())) or "0"
        if not r.tasks:
            t.add_row(r.node, alive, "(no health yet)", "", "", "", "", "", drops)
            continue
        for i, (name, st) in enumerate(sorted(r.tasks.items())):
            rate = "-" if st["rate"] is None else f"{st['rate']:.4g}"
            nominal = f" / {1 / st['period']:.4g}" if st.get("period") else ""
            t.add_row(r.node if i == 0 else "", alive if i == 0 else "", name, rate + nominal, _ms(st["late_p99"]),
                      _ms(st["exec_p99"]), str(st["overruns"]), str(st["skipped"]), drops if i == 0 else "")
    return t
