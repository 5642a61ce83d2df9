"""The fault catalogue of the two-host profile in network namespaces: partitions, delay and jitter, stalls,
router crashes (``tcp`` layout) and datagram loss (``udp`` layout), and the plant's stalls of the mesh in the two-host
and the secured profile (``tcp``, ``secure``: long variants); registered in :data:`deploy.faults.registry.FAULTS`.

The rt host (router_rt, plant, arm) keeps its ground truth observable throughout (its own probe); the
linux host (router_linux, base, telemetry) is seen by a second probe, so the base's own commands are
known even while the link is cut. The probes share ``time.monotonic()``: a command seen by both gives
the one-way delay of the link.
"""

from __future__ import annotations

import statistics
import time

from deploy.faults.actions import down, freeze
from deploy.faults.check import BACKGROUND_STOPS, STALE, Trial, now
from deploy.faults.mesh import PLANT_STALLS, freeze_plant, plant_stall
from deploy.faults.registry import fault


def _cut(T: Trial, t0: float, t1: float) -> None:
    """The checks shared by every fault that cuts the base off the plant until ``t1``."""
    T.rest(T.dl.base_timeout + T.dl.settle, until=t1)
    braked = [r for r in T.truth.get("truth", since=t0, until=t1) if r["braked"]]
    T.note("the arm kept control on the rt host" if not braked else f"brakes on in {len(braked)} samples")
    T.checkpoint()
    T.rose("plant", "base_cmd_timeouts")


def _partition(T: Trial, seconds: float) -> None:
    S = T.sys
    t0 = T.mark(S.link(False))
    time.sleep(seconds)
    t1 = S.link(True)
    T.base_zero()
    _cut(T, t0, t1)
    T.rose("base", STALE, label="stale inputs")
    gone = [r for r in S.probe_of("plant").timeline.get("alive", since=t0, node="base") if not r["up"]]
    T.note(f"the rt host lost the base's liveliness after {gone[0]['t'] - t0:.1f} s (lease)" if gone
           else "liveliness kept (within the lease)")
    T.recovered(t1, ("commanded", "tracking", "active"))
    T.ground_truth_safe(t0, now())


@fault("partition 2 s", "tcp", "link down within the 3 s lease: the rt host carries on (the arm keeps control); base: "
       "inputs stale -> zero velocity; plant: no base command for 1.5 s -> base to rest; link up: commands resume")
def partition(T: Trial) -> None:
    _partition(T, 2.0)


@fault("partition 5 s", "tcp", "link down beyond the 3 s lease: as a short partition, and the routers drop the "
       "session, then reconnect when the link is back")
def partition_long(T: Trial) -> None:
    _partition(T, 5.0)


@fault("partition 15 s", "tcp", "a long partition: as above, held 15 s", long=True)
def partition_15(T: Trial) -> None:
    _partition(T, 15.0)


@fault("delay 150 ms + jitter 100 ms", "tcp", "late but within the thresholds: the base judges odometry and scans "
       "by their content's plant time (up to 250 ms later than the quickest delivery) against 0.5 s, the plant a base "
       "command by the odometry it was computed from against 1 s: no safety stop, no command refused (cmd_stale); "
       "the base acts on older data; no contact")
def delay(T: Trial) -> None:
    S = T.sys
    S.shape(delay=0.15, jitter=0.1)
    t0 = T.mark()
    time.sleep(5.0)
    S.shape(delay=0.0, jitter=0.0)
    t1 = now()
    sent = {r["seq"]: r["t"] for r in S.probe_of("base").timeline.get("cmd", since=t0 + 0.5, until=t1, snd="base")}
    got = {r["seq"]: r["t"] for r in S.probe_of("plant").timeline.get("cmd", since=t0, snd="base")}
    d = sorted(got[s] - t for s, t in sent.items() if s in got)
    if T.require(bool(d), "no base command crossed the link"):
        T.note(f"one-way delay of base commands: median {1e3 * statistics.median(d):.0f} ms, max {1e3 * d[-1]:.0f} ms "
               f"({len(d)} commands)")
        T.require(statistics.median(d) >= 0.1, "the relay did not delay the link")
    T.checkpoint()
    T.unchanged("base", STALE, tolerate=BACKGROUND_STOPS)
    T.unchanged("plant", ("base_cmd_timeouts", "cmd_stale"))
    T.recovered(t1, ("commanded", "tracking", "active"))
    T.ground_truth_safe(t0, now())


@fault("stall 2.5 s", "tcp", "nothing crosses for 2.5 s, then a burst: base zero velocity (inputs stale) but its "
       "commands are held too, so the plant's own timeout (1.5 s) brings the base to rest; then control resumes")
def stall(T: Trial) -> None:
    S = T.sys
    t0 = T.mark()
    S.shape(stall=2.5)
    time.sleep(2.5)
    t1 = now()
    _cut(T, t0, t1)
    T.rose("base", STALE, label="stale inputs")
    T.recovered(t1, ("commanded", "tracking", "active"))
    T.ground_truth_safe(t0, now())


@fault("kill -9 router_rt", "tcp", "plant and arm lose each other (their router): the plant's watchdog brakes and "
       "holds the base (base_held_for_arm), whose commands time out too; every client reconnects to the restarted "
       "router")
def kill_router_rt(T: Trial) -> None:
    t0, t1 = down(T, "router_rt", 2.0)
    T.note("ground truth unobservable during the outage (the rt probe's route is that router): judged by counters")
    T.recovered(t1, ("alive", "released", "ref", "commanded"))
    T.checkpoint()
    T.rose("plant", "watchdog_trips")
    T.rose("plant", "base_held_for_arm")
    T.rose("plant", "base_cmd_timeouts")
    T.ground_truth_safe(t0, now())


@fault("SIGSTOP router_rt 2 s", "tcp", "a frozen router keeps its sockets open (no link error, within the lease): "
       "plant and arm lose each other, the plant's watchdog brakes and holds the base (base_held_for_arm), whose "
       "commands time out too; after SIGCONT the queued traffic flows and control resumes")
def freeze_router_rt(T: Trial) -> None:
    t0, t1 = freeze(T, "router_rt", 2.0)
    T.note("ground truth unobservable while it is frozen (the rt probe's route is that router): judged by counters")
    T.recovered(t1, ("released", "ref", "commanded", "tracking"))
    T.checkpoint()
    T.rose("plant", "watchdog_trips")
    T.rose("plant", "base_held_for_arm")
    T.rose("plant", "base_cmd_timeouts")
    T.ground_truth_safe(t0, now())


@fault("kill -9 router_linux", "tcp", "the linux host is cut off: the plant times the base out to rest; base and "
       "telemetry reconnect to the restarted router",
       long=True)  # long variant: once in a loaded CI-like run the rest of the base was never seen by the probe

def kill_router_linux(T: Trial) -> None:
    t0, t1 = down(T, "router_linux", 2.0)
    _cut(T, t0, t1)
    T.recovered(t1, ("alive", "commanded", "tracking", "active"))
    T.ground_truth_safe(t0, now())


def _loss(T: Trial, p: float, seconds: float) -> dict:
    S = T.sys
    before = S.shape(stats=True)["stats"]
    t0 = T.mark()
    S.shape(loss=p)
    time.sleep(seconds)
    after = S.shape(loss=0.0)["stats"]
    t1 = now()
    lost = sum(after.get(k, 0) - before.get(k, 0) for k in ("udp_up_lost", "udp_down_lost"))
    total = sum(after.get(k, 0) - before.get(k, 0) for k in ("udp_up_in", "udp_down_in"))
    T.note(f"relay dropped {lost} of {total} datagrams")
    T.require(lost > 0, "the relay dropped nothing")
    T.checkpoint()
    stops = T.deltas("base", STALE)
    T.note(f"base safety stops {sum(stops.values())}")
    T.recovered(t1, ("commanded", "tracking", "active"))
    T.ground_truth_safe(t0, now())
    return stops


@fault("loss 30 % (UDP)", "udp", "datagrams lost on the inter-host link: lost messages are gone (receivers count them "
       "missed), the rest arrive fresh; the system keeps going; never moves blind; no contact")
def loss(T: Trial) -> None:
    _loss(T, 0.3, 6.0)
    T.rose("base", ("arm/gripper_ref:missed", "plant/scan:missed", "plant/odom:missed"), label="missed inputs")


@fault("loss 90 % (UDP)", "udp", "the link nearly dead: the base stops on stale inputs, the plant's timeout stops a "
       "base it no longer hears; never moves blind on an old command; resumes when the loss ends")
def loss_heavy(T: Trial) -> None:
    _loss(T, 0.9, 4.0)


@fault("loss 30 % for 30 s (UDP)", "udp", "as loss 30 %, held 30 s", long=True)
def loss_long(T: Trial) -> None:
    _loss(T, 0.3, 30.0)


# the plant's stalls of the mesh, with the plant and the arm on the rt host's router, and in the secured profile
# (every link TLS through its router): long variants, run by name or with --long
for _s in PLANT_STALLS:
    fault(f"SIGSTOP plant {_s:g} s (two hosts)", "tcp", plant_stall(_s), long=True)(
        lambda T, s=_s: freeze_plant(T, s))
    fault(f"SIGSTOP plant {_s:g} s (secured)", "secure", plant_stall(_s), long=True)(
        lambda T, s=_s: freeze_plant(T, s))
