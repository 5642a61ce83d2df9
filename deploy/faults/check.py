"""Judging one fault from ground truth: the checks behind one row of the fault matrix.

A :class:`Trial` watches a running :class:`~deploy.faults.system.System` through its probes: ground
truth (``plant/truth``: brakes, base speed, clearance, contact, joint angles), the arm's reference
(C, s), the base's commands, and every node's health counters. Times are ``time.monotonic()``
seconds, one clock for every process and namespace of the machine, so "time to safe state" is the
moment the first ground-truth sample in the safe state was *sent* (its sender's stamp, on the
probes' clock: ``Timeline.event_time``; a probe the machine keeps waiting does not make a safe state
look late) minus the moment the fault was injected.

Deadlines are docs/design.md's ("Safety behaviour", :class:`Deadlines`, from the scenario's parameters)
plus :data:`SLACK_S`: ground truth is sampled at 65 Hz and health at 1 Hz, and this machine stalls a
process for 5 to 40 ms several times a second. Every figure in a row is measured, never assumed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from common.scenario import Scenario
from common.topics import HEALTH, TABLE
from deploy.report import excursion as ex

SLACK_S = ex.SLACK_S  #: [s] allowance on every deadline (observation resolution and this machine's stalls)
REST_SPEED = 0.005  #: [m/s] the base is at rest below this
MOVING_SPEED = 0.02  #: [m/s] a fault on a moving base is injected above this
HEALTH_FRESH_S = 2.5  #: [s] a node whose health (1 Hz) the probe has not had for this long is not observed
#: [s] longest wait for the system to resume after a fault clears: a restarted process starts in 1 to 2 s on
#: a quiet machine, but took up to 35 s here while three systems ran at once (measured)
RECOVER_S = 30.0
DROP_REASONS = ("format", "size", "version", "nonfinite", "type", "field", "length")  #: decoder refusals
STALE = ("odom_stale", "ref_stale", "scan_stale", "no_odom")  #: the base node's safety stops
#: base safety steps tolerated in a window where none is expected: on this machine, under other work, the base
#: (not real-time) misses its odometry for 0.5 s about once a minute without any fault (measured, 40 s runs)
BACKGROUND_STOPS = 1
#: who receives each topic, the telemetry bridge included, health too (common.topics)
RECEIVERS: dict[str, tuple[str, ...]] = {t.key: t.all_receivers for t in (*TABLE, *HEALTH)}
#: the links that carry a 1 kHz stream (the joint states and torques between plant and arm)
_KHZ_LINKS = [{t.publisher, *t.receivers} for t in TABLE if t.nominal_hz >= 1000.0]
#: the slow topics and receivers whose loss is judged: links that carry no 1 kHz stream. The plant -> arm link also
#: carries the joint states, and zenoh drops a message there now and then under load, without any fault (its
#: congestion control drops rather than blocks): the arm's missed odometry is reported, not judged
SLOW_TOPICS = {t.key: rs for t in TABLE if t.nominal_hz < 1000.0
               if (rs := tuple(r for r in t.receivers if {t.publisher, r} not in _KHZ_LINKS))}


@dataclass(frozen=True)
class Deadlines:
    """docs/design.md's deadlines [s] for one scenario."""

    brake: float  #: plant: no accepted torque this long (plant ticks, every tick counted) -> brakes
    base_timeout: float  #: plant: no base command for three base periods -> decelerate
    settle: float  #: plant: from V_max to rest under the acceleration limit and the lag
    stale: float  #: base node: an input older than its threshold, seen at the next 2 Hz step -> zero velocity
    hold: float  #: arm: odometry older than its threshold, seen at the next Cartesian step -> C = 0

    @classmethod
    def of(cls, sc: Scenario) -> Deadlines:
        p = sc.params
        base_period = 1.0 / p.rates.base_hz
        return cls(brake=p.safety.torque_timeout_s,
                   base_timeout=p.safety.base_cmd_timeout_periods * base_period,
                   settle=p.paper.V_max / p.plant.base_accel_max + 3.0 * p.plant.base_lag_s,
                   stale=max(p.safety.ref_stale_s, p.safety.scan_stale_s, p.safety.odom_stale_s) + base_period,
                   hold=p.safety.odom_stale_s + 1.0 / p.rates.cart_hz)


@dataclass
class Row:
    """One row of the fault matrix."""

    fault: str
    expected: str
    observed: str = ""
    t_safe: str = "n/a"
    recovered: str = "n/a"
    ok: bool = True  #: the row holds (a skipped row does not)
    problems: list[str] = field(default_factory=list)
    skipped: str = ""  #: why the fault was not run (then the row neither holds nor fails)
    excursion: str = "not checked"  #: the gripper's excursion and its bound (:meth:`Trial.excursion`)
    unchecked: list[str] = field(default_factory=list)  #: checks that could not be made (then the row is no pass)

    @property
    def status(self) -> str:
        """``"skipped"``, ``"fails"``, ``"not checked"`` (nothing failed, but a check could not be made) or
        ``"holds"``."""
        return ("skipped" if self.skipped else "fails" if not self.ok else "not checked" if self.unchecked
                else "holds")


def now() -> float:
    return time.monotonic()


def sent_times(recs: list[dict]) -> list[float]:
    """Sending times of one sender's records (``Timeline.event_time`` for many at once): each record's stamp plus
    the least ``t - st`` of its process (its incarnation ``inc``, and records whose offsets lie within 1 s of each
    other)."""
    d = [r["t"] - r["st"] for r in recs]
    offset = [0.0] * len(d)
    by_inc: dict[Any, list[int]] = {}
    for i, r in enumerate(recs):
        by_inc.setdefault(r.get("inc"), []).append(i)
    for idx in by_inc.values():
        order = sorted(idx, key=d.__getitem__)
        start = 0
        for k in range(1, len(order) + 1):
            if k == len(order) or d[order[k]] - d[order[k - 1]] > 1.0:
                for j in order[start:k]:
                    offset[j] = d[order[start]]
                start = k
    return [r["st"] + o for r, o in zip(recs, offset)]


class Trial:
    """The checks of one fault on a running system ``sys``; :meth:`row` is the verdict."""

    def __init__(self, sys, name: str, expected: str, dl: Deadlines) -> None:
        self.sys, self.name, self.expected, self.dl = sys, name, expected, dl
        self.truth = sys.truth_probe.timeline
        self.notes: list[str] = []
        self.problems: list[str] = []
        self.safe: dict[str, float] = {}
        self.recovery = "n/a"
        self.t_recovered: float | None = None  #: [s] when the system had resumed (:meth:`recovered`)
        self.t_cleared: float | None = None  #: [s] when the fault ended (:meth:`cleared`)
        self.excursion_text = "not checked"
        self.unchecked: list[str] = []
        self.t0 = now()

    # ---------------------------------------------------------------- bookkeeping
    def note(self, text: str) -> None:
        self.notes.append(text)

    def require(self, cond: bool, problem: str) -> bool:
        if not cond:
            self.problems.append(problem)
        return cond

    def mark(self, t: float | None = None) -> float:
        """The moment of injection (deadlines count from it)."""
        self.t0 = now() if t is None else t
        return self.t0

    def cleared(self, t: float | None = None) -> float:
        """The moment the fault ended (the excursion's window ends ``AFTER_S`` after it, or after the recovery)."""
        self.t_cleared = now() if t is None else t
        return self.t_cleared

    def row(self) -> Row:
        t_safe = ", ".join(f"{k} {v:.2f} s" for k, v in self.safe.items()) or "n/a"
        return Row(self.name, self.expected, "; ".join(self.notes), t_safe, self.recovery, not self.problems,
                   list(self.problems), excursion=self.excursion_text, unchecked=list(self.unchecked))

    # ---------------------------------------------------------------- preconditions
    def steady(self, moving: bool = True, timeout: float = 10.0) -> None:
        """Wait until every node runs and is alive, ground truth flows, the brakes are off (and the base moves)."""
        end = now() + timeout
        while now() < end:
            tr = self.truth.last("truth")
            ok = (all(self.sys.alive(n) for n in self.sys.members()) and tr is not None and now() - tr["t"] < 0.3
                  and not tr["braked"] and not self._silent())
            if ok and (not moving or tr["v"] > MOVING_SPEED):
                return
            time.sleep(0.05)
        tr = self.truth.last("truth")
        if tr is None or now() - tr["t"] > 0.3 or not all(self.sys.alive(n) for n in self.sys.members()):
            raise RuntimeError(f"the system is not running before the fault (alive: "
                               f"{[n for n in self.sys.members() if self.sys.alive(n)]})")
        if self._silent():
            raise RuntimeError(f"the probe receives nothing from {', '.join(self._silent())} before the fault")
        if moving:
            self.note(f"(base at {tr['v']:.3f} m/s when injected)")

    def _silent(self) -> list[str]:
        """Running nodes whose health (1 Hz) has not reached the probe lately: a link the fault would miss."""
        return [n for n in self.sys.members() if self.sys.health(n, after=now() - HEALTH_FRESH_S) is None]

    # ---------------------------------------------------------------- ground truth
    def _deadline(self, label: str, t: float | None, deadline: float, what: str) -> float | None:
        if t is None:
            self.require(False, f"{what}: never seen")
            return None
        dt = t - self.t0
        self.safe[label] = max(dt, 0.0)
        self.require(dt <= deadline + SLACK_S, f"{what} after {dt:.2f} s (deadline {deadline:.2f} s + {SLACK_S} s)")
        return dt

    def _sent(self, tl, recs: list[dict]) -> float | None:
        """When the first of ``recs`` was sent (its sender's clock, on the probes' clock), None if there is none."""
        return tl.event_time(recs[0]) if recs else None

    def brakes(self, deadline: float | None = None) -> float | None:
        """First ground truth with the brakes on after the injection."""
        recs = [r for r in self.truth.get("truth", since=self.t0) if r["braked"]]
        dt = self._deadline("brake", self._sent(self.truth, recs), deadline or self.dl.brake, "brakes")
        if dt is not None:
            self.note(f"brakes on after {1e3 * dt:.0f} ms")
        return dt

    def rest(self, deadline: float, until: float) -> float | None:
        """First ground truth from which the base stays at rest until ``until``."""
        recs = self.truth.get("truth", since=self.t0, until=until)
        if not self.require(bool(recs), "no ground truth while the fault lasted"):
            return None
        first = None
        for r in reversed(recs):
            if r["v"] >= REST_SPEED:
                break
            first = r
        dt = self._deadline("rest", self._sent(self.truth, [first] if first else []), deadline, "base at rest")
        if dt is not None:
            self.note(f"base at rest after {dt:.2f} s")
        return dt

    def c_zero(self, deadline: float | None = None, until: float | None = None) -> float | None:
        """First gripper reference with C = 0 (the arm holds) after the injection; with ``until``, the first from
        which every reference sent until then has C = 0 (the hold the fault causes, not a passing C = 0 of the moments
        before it: the arm holds a tick or two whenever this machine holds up its joint states, and C is 0 wherever
        the reference leaves the coordination region). Returns its sending time (probe clock), None if none."""
        tl = self.sys.probe_of("arm").timeline
        if until is None:
            recs = [r for r in tl.get("ref", since=self.t0, snd="arm") if r["C"] == 0]
            t = self._sent(tl, recs)
        else:
            near = tl.get("ref", since=self.t0 - 5.0, until=until + 5.0, snd="arm")
            sent = [(ts, r) for r, ts in zip(near, sent_times(near)) if self.t0 <= ts <= until]
            t = None
            for ts, r in reversed(sent):
                if r["C"] != 0:
                    break
                t = ts
        dt = self._deadline("C=0", t, deadline or self.dl.hold, "C = 0")
        if dt is not None:
            self.note(f"C = 0 after {dt:.2f} s")
        return t

    def base_zero(self, deadline: float | None = None) -> float | None:
        """First zero-velocity command the base node publishes after the injection (seen on its own host)."""
        tl = self.sys.probe_of("base").timeline
        recs = [r for r in tl.get("cmd", since=self.t0, snd="base") if r["vx"] == 0 and r["vy"] == 0]
        dt = self._deadline("v=0", self._sent(tl, recs), deadline or self.dl.stale, "base command zero")
        if dt is not None:
            self.note(f"base node commands zero after {dt:.2f} s")
        return dt

    def holds(self, t_from: float, t_to: float, tol: float = 0.02) -> None:
        """The arm keeps its pose: every joint within ``tol`` [rad] over [t_from, t_to], judged by the truth
        samples' sending times (``t_from`` is one, from :meth:`c_zero`): a probe the machine keeps waiting
        receives samples late, and by arrival the window would take in motion from before the hold began."""
        near = self.truth.get("truth", since=t_from - 5.0, until=t_to + 5.0)
        recs = [r for r, t in zip(near, sent_times(near)) if t_from <= t <= t_to]
        if not recs:
            return
        span = max(max(r["q"][j] for r in recs) - min(r["q"][j] for r in recs) for j in range(6))
        self.note(f"arm joints moved {span:.3f} rad while holding")
        self.require(span <= tol, f"the arm did not hold its pose (joints moved {span:.3f} rad > {tol})")

    def ground_truth_safe(self, t_from: float, t_to: float) -> None:
        """No contact, and the base never moves on a base command older than the plant's timeout (+ settle), by
        the age of the command the plant itself reports applying."""
        recs = self.truth.get("truth", since=t_from, until=t_to)
        if not recs:
            return
        contact = [r for r in recs if r["contact"]]
        self.require(not contact, f"CONTACT with an obstacle at clearance {min(r['clr'] for r in recs):.3f} m")
        # the age of the command the plant applies is ground truth (Truth.cmd_age, plant time since it arrived):
        # what the probes see of the commands would depend on their own links (a probe re-linking to a restarted
        # base after the plant did saw the base "move blind" for seconds)
        limit = self.dl.base_timeout + self.dl.settle + SLACK_S
        blind = max((r["ca"] for r in recs if r["v"] >= REST_SPEED and r["ca"] >= 0.0), default=0.0)
        self.require(blind <= limit, f"the base moved {blind:.2f} s after its last command (limit {limit:.2f} s)")

    def plant_time(self, t_before: float, t_after: float) -> None:
        """Plant time across a stall of the plant: it must catch up (fixed steps), not stretch. Plant time minus the
        plant's own clock, from the last sample sent before ``t_before`` to one sent a second after ``t_after`` (waits
        until that one is in; without either sample the check is not made: not checked, never a pass)."""
        tl = self.truth
        wait = t_after + 1.0 + SLACK_S - now()  # a sample sent a second after the stall is in by then
        if wait > 0:
            time.sleep(wait)
        a = [r for r in tl.get("truth", since=t_before - 2.0, until=t_before + 2.0) if tl.event_time(r) < t_before]
        b = [r for r in tl.get("truth", since=t_after + 1.0, until=t_after + 4.0) if tl.event_time(r) > t_after + 1.0]
        if not (a and b):
            what = "no ground truth " + ("before the stall" if not a else "a second after the stall")
            self.note(f"plant time: not checked ({what})")
            self.unchecked.append(f"plant time: {what}")
            return
        lag = (b[0]["st"] - b[0]["pt"]) - (a[-1]["st"] - a[-1]["pt"])
        self.note(f"plant time {1e3 * lag:.0f} ms behind its clock a second after the stall")
        self.require(abs(lag) < 0.1, f"plant time did not catch up: {lag:.2f} s behind its clock")

    # ---------------------------------------------------------------- the gripper's excursion
    def excursion(self, t_end: float, params) -> None:
        """The gripper's excursion (:mod:`deploy.report.excursion`) from ``BEFORE_S`` before the injection to
        ``AFTER_S`` after the recovery (a row that judged none: after the fault :meth:`cleared`; a recovery that
        failed, or no moment of clearing: after ``t_end``, the end of its procedure), against its
        bound, with the steady error of the second before the injection and the base's speed then (its truth, or
        the command it was on, whichever is larger). Beyond the bound (or its z part) the row fails; without the
        samples to judge it, it is not checked (never a pass)."""
        if self.t_recovered is not None:
            end = self.t_recovered
        else:  # no recovery judged: after the fault cleared; a recovery that failed: all the row watched
            end = t_end if self.recovery == "no" or self.t_cleared is None else self.t_cleared
        t_from, t_to = self.t0 - ex.BEFORE_S, end + ex.AFTER_S
        wait = t_to + SLACK_S - now()  # the last samples of the window are in by then
        if wait > 0:
            time.sleep(wait)
        samples = self.samples(t_from - 1.0, t_to + 1.0)
        st = ex.steady(samples, t_from, self.t0)
        x = ex.excursion(samples, t_from, t_to)
        if st is None or x is None:
            what = "no gripper reference paired with ground truth " + ("before the fault" if st is None else
                                                                        "in the window")
            self.excursion_text = f"not checked: {what}"
            self.unchecked.append(f"excursion: {what}")
            return
        if st[0] > ex.STEADY_MAX:
            what = f"the gripper was {st[0]:.3f} m off its reference before the fault (not steady: > {ex.STEADY_MAX} m)"
            self.excursion_text = f"{x.e:.3f} m (z {x.e_z:.3f} m), not checked: {what}"
            self.unchecked.append(f"excursion: {what}")
            return
        v0 = self.base_speed(t_from, self.t0)
        b = ex.bound(params, *st, v0)
        self.excursion_text = (f"{x.e:.3f} m (z {x.e_z:.3f} m) at {x.t_max - self.t0:+.1f} s; bound {b.total:.3f} m "
                               f"(z {b.z:.3f} m)")
        self.require(x.e <= b.total, f"gripper excursion {x.e:.3f} m > bound {b.formula()} (base {v0:.3f} m/s)")
        self.require(x.e_z <= b.z, f"gripper excursion in z {x.e_z:.3f} m > steady z error {b.steady_z:.3f} + "
                                   f"{ex.DZ:g} m")

    def samples(self, t_from: float, t_to: float) -> list[ex.Sample]:
        """Ground truth sent in [t_from, t_to] paired with the arm's references
        (:func:`deploy.report.excursion.pair`)."""
        near = [r for r in self.truth.get("truth", since=t_from - 5.0, until=t_to + 5.0) if "rg" in r]
        truth = [(t, r["st"], r.get("inc", 0), r["rg"]) for r, t in zip(near, sent_times(near)) if t_from <= t <= t_to]
        refs = [(r["tp"], r["rdg"]) for r in self.sys.probe_of("arm").timeline.get(
            "ref", since=t_from - 5.0, until=t_to + 5.0, snd="arm") if "tp" in r]
        return ex.pair(truth, refs)

    def base_speed(self, t_from: float, t_to: float) -> float:
        """The base's speed [m/s] over [t_from, t_to]: the largest true speed or commanded speed (the latest command
        before ``t_to`` included)."""
        v = [r["v"] for r in self.truth.get("truth", since=t_from, until=t_to)]
        cmds = self.sys.probe_of("base").timeline.get("cmd", since=t_from - 1.0, until=t_to, snd="base")
        v += [math.hypot(c["vx"], c["vy"]) for c in cmds]
        return max(v, default=0.0)

    # ---------------------------------------------------------------- health counters
    def checkpoint(self, settle: float = 0.5) -> float:
        """Counter deltas from here on compare the injection with the first health message sent ``settle`` [s]
        after this moment (messages still queued in a busy receiver are counted by then)."""
        self.t_check = now() + settle
        return self.t_check

    def deltas(self, node: str, names: tuple[str, ...], since: float | None = None) -> dict[str, int]:
        """How much each of ``names`` of ``node`` rose from ``since`` (default: the injection) to its first health
        message after the checkpoint."""
        since = self.t0 if since is None else since
        rec = self.sys.wait_health(node, after=getattr(self, "t_check", None) or now(), timeout=4.5)
        if rec is None:
            self.require(False, f"no health from {node}")
            return dict.fromkeys(names, 0)
        tl = self.sys.probe_of(node).timeline
        # the same process (incarnation): a restarted one counts from 0
        before = tl.get("health", until=since, node=node, inc=rec.get("inc"))
        c0 = before[-1]["c"] if before else {}
        return {n: int(rec["c"].get(n, 0)) - int(c0.get(n, 0)) for n in names}

    def rose(self, node: str, name: str | tuple[str, ...], at_least: int = 1, label: str | None = None) -> int:
        """Require that ``name`` (or the sum of several) rose by ``at_least``; noted in the row."""
        names = (name,) if isinstance(name, str) else name
        d = sum(self.deltas(node, names).values())
        what = label or "+".join(names)
        self.note(f"{node}: {what} +{d}")
        self.require(d >= at_least, f"{node} did not count {what} (+{d}, expected >= {at_least})")
        return d

    def unchanged(self, node: str, names: tuple[str, ...], tolerate: int = 0) -> None:
        """Require that ``names`` rose by at most ``tolerate`` in all (0: none did; no safety stop was needed)."""
        rose = {n: v for n, v in self.deltas(node, names).items() if v}
        if rose:
            self.note(f"{node}: {', '.join(f'{k} +{v}' for k, v in rose.items())}")
        self.require(sum(rose.values()) <= tolerate, f"{node} counted {rose}" + (f" (tolerated {tolerate})"
                                                                                   if tolerate else ""))

    def nothing_lost(self, topics: dict[str, tuple[str, ...]]) -> None:
        """Valid messages were not lost: no receiver saw a gap in the seq numbers (``<topic>:missed``)."""
        for topic, nodes in topics.items():
            for node in nodes:
                self.unchanged(node, (f"{topic}:missed",))

    # ---------------------------------------------------------------- recovery
    def recovered(self, since: float, need: tuple[str, ...], timeout: float = RECOVER_S) -> float | None:
        """Wait until every condition of ``need`` holds; records and returns the time from ``since``.

        alive: every node alive and heard (health) since; released: brakes off; ref: the arm publishes;
        tracking: C > 0 and s advancing; commanded: base commands reach the plant's host; active: the base
        moves or is told to.
        """
        end = since + timeout
        missing: list[str] = []
        while now() < end:
            missing = [c for c in need if not self._holds(c, since)]
            if not missing:
                self.t_recovered = now()
                dt = self.t_recovered - since
                self.recovery = f"yes, {dt:.1f} s"
                return dt
            if "tracking" in missing and now() - since > 10.0 and self._arm_stuck():
                break
            time.sleep(0.1)
        self.recovery = "no"
        self.require(False, f"not resumed {now() - since:.0f} s after the fault cleared: {', '.join(missing)} "
                            f"({self._state()})")
        return None

    def _arm_stuck(self, window: float = 5.0) -> bool:
        """The arm refuses every IK step (``ik_jump`` at about its Cartesian rate): waiting longer will not help."""
        recs = self.sys.probe_of("arm").timeline.get("health", since=now() - window, node="arm")
        if len(recs) < 2 or recs[0].get("inc") != recs[-1].get("inc"):  # not one process over the window
            return False
        rate = (recs[-1]["c"].get("ik_jump", 0) - recs[0]["c"].get("ik_jump", 0)) / (recs[-1]["t"] - recs[0]["t"])
        return rate > 30.0

    def _state(self) -> str:
        """What the probes see now (for a failure message)."""
        t, sysm = now(), self.sys
        tr, ref = self.truth.last("truth"), sysm.probe_of("arm").timeline.last("ref", snd="arm")
        cmd = sysm.probe_of("plant").timeline.last("cmd", snd="base")
        base, arm = sysm.health("base"), sysm.health("arm")
        parts = [f"truth {t - tr['t']:.1f} s ago, braked {tr['braked']}, |v| {tr['v']:.3f}" if tr else "no truth",
                 f"ref {t - ref['t']:.1f} s ago, s {ref['s']:.3f}, C {ref['C']:.2f}" if ref else "no reference",
                 f"base cmd {t - cmd['t']:.1f} s ago ({cmd['vx']:.3f}, {cmd['vy']:.3f})" if cmd else "no base command",
                 "alive " + ",".join(n for n in sysm.members() if sysm.alive(n))]
        for node, h in (("base", base), ("arm", arm)):
            if h:
                parts.append(f"{node} counters " + ", ".join(f"{k} {v}" for k, v in h["c"].items() if ":" not in k))
        return "; ".join(parts)

    def _holds(self, cond: str, since: float) -> bool:
        t, sysm = now(), self.sys
        if cond == "alive":  # every node runs, holds its token, and its health has been heard since
            return all(sysm.procs[n].running() and sysm.alive(n) and sysm.health(n, after=since) is not None
                       for n in sysm.members())
        if cond == "released":
            tr = self.truth.last("truth")
            return tr is not None and t - tr["t"] < 0.3 and not tr["braked"]
        refs = sysm.probe_of("arm").timeline.get("ref", since=t - 1.5, snd="arm")
        if cond == "ref":
            return bool(refs) and t - refs[-1]["t"] < 0.5
        if cond == "tracking":
            return len(refs) > 10 and refs[-1]["C"] > 0 and refs[-1]["s"] > refs[0]["s"]
        cmds = sysm.probe_of("plant").timeline.get("cmd", since=t - 1.5, snd="base")
        if cond == "commanded":
            return bool(cmds)
        if cond == "active":
            tr = self.truth.last("truth")
            return bool(cmds) and (math.hypot(cmds[-1]["vx"], cmds[-1]["vy"]) > 0 or
                                   (tr is not None and tr["v"] > MOVING_SPEED))
        raise ValueError(f"unknown recovery condition {cond!r}")
