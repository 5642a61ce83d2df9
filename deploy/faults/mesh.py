"""The fault catalogue of the loopback mesh: bad input, duplicates, stamps, stale odometry and scans, a silent laser
under the localisation, frozen and killed processes (registered in :data:`deploy.faults.registry.FAULTS`; see
:mod:`deploy.faults.registry` for the expected behaviours).

Bad input goes out through the probe (``deploy.faults.probe``); its drops are read back from the health of
every receiver (:data:`deploy.faults.check.RECEIVERS`) and its warnings from their logs.
"""

from __future__ import annotations

import math
import time

from common.bus import STREAM_DROPS
from common.scenario import load
from common.topics import in_use
from deploy.faults.actions import down, freeze, signalled
from deploy.faults.check import (
    BACKGROUND_STOPS,
    DROP_REASONS,
    RECEIVERS,
    SLACK_S,
    SLOW_TOPICS,
    STALE,
    Trial,
    now,
    sent_times,
)
from deploy.faults.inject import BAD_KINDS, OUT_OF_RANGE
from deploy.faults.registry import fault

REPLAYED = ("plant/odom", "plant/scan", "arm/gripper_ref", "base/cmd_vel", "plant/joint_state", "arm/joint_torque")
N_BAD, N_REPLAY = 4, 3  #: messages per (topic, kind) of bad input; replays per topic
WARN_INTERVAL_S = 5.0  #: the bus's rate limit: one warning per (topic, reason) per this many seconds


# ---------------------------------------------------------------- bad input (mesh)

@fault("bad input", "mesh", "every topic x 8 kinds of bad payload: each receiver counts a drop by topic and reason "
       "and warns once per 5 s; nothing valid lost, nothing crashes")
def bad_input(T: Trial) -> None:
    S = T.sys
    pr = S.probe_of("plant")
    params = load(S.scenario).params  # a topic its scenario switches off has no subscriber to count
    topics = [t for t, r in RECEIVERS.items() if set(r) <= set(S.members()) and in_use(t, params)]
    log0 = {n: len(S.procs[n].text()) for n in S.members()}
    t0 = T.mark()
    pr.command("bad", topics=topics, kinds=list(BAD_KINDS), n=N_BAD, gap=0.002)
    t1 = T.cleared()
    T.note(f"{len(topics)} topics x {len(BAD_KINDS)} kinds x {N_BAD} in {t1 - t0:.1f} s")
    time.sleep(0.3)
    T.checkpoint()
    counted = 0
    for topic in topics:
        for node in RECEIVERS[topic]:
            d = T.deltas(node, tuple(f"{topic}:{r}" for r in DROP_REASONS))
            counted += sum(d.values())
            for kind, reason in BAD_KINDS.items():
                if reason:
                    T.require(d[f"{topic}:{reason}"] >= N_BAD, f"{node} counted {d[f'{topic}:{reason}']} of "
                              f"{N_BAD} {kind} payloads on {topic} as {reason}")
            T.require(sum(d.values()) >= N_BAD * len(BAD_KINDS), f"{node} counted {sum(d.values())} bad payloads "
                      f"on {topic} of {N_BAD * len(BAD_KINDS)}")
    T.note(f"{counted} drops counted in health")
    allowed = 1 + int((now() - t0) // WARN_INTERVAL_S)
    warned = 0
    for node in S.members():
        text = S.procs[node].text()[log0[node]:]
        for topic in (t for t in topics if node in RECEIVERS[t]):
            for reason in {r for r in BAD_KINDS.values() if r}:
                k = text.count(f"dropped message on {topic} ({reason})")
                warned += k
                T.require(1 <= k <= allowed, f"{node}: {k} warnings for {topic} ({reason}), expected 1..{allowed}")
    T.note(f"{warned} warnings logged")
    T.nothing_lost(SLOW_TOPICS)
    T.unchanged("base", STALE, tolerate=BACKGROUND_STOPS)
    T.unchanged("arm", ("odom_stale",), tolerate=BACKGROUND_STOPS)
    gaps = [b["t"] - a["t"] for a, b in zip(T.truth.get("truth", since=t0), T.truth.get("truth", since=t0)[1:])]
    T.note(f"longest ground-truth gap {max(gaps, default=0):.2f} s")
    T.require(all(S.procs[n].running() for n in S.members()), "a node died")


@fault("duplicated messages", "mesh", "a message received twice is dropped and counted (duplicate or, on 1 kHz "
       "topics, reordered) by every receiver; the stream goes on")
def duplicates(T: Trial) -> None:
    _replay(T, back=0)


@fault("reordered messages", "mesh", "an older message arriving late is dropped and counted (reordered) by every "
       "receiver; the stream goes on")
def reordered(T: Trial) -> None:
    _replay(T, back=3)


def _replay(T: Trial, back: int) -> None:
    S = T.sys
    pr = S.probe_of("plant")
    T.mark()
    pr.command("replay", topics=list(REPLAYED), back=back, n=N_REPLAY, fresh=True)
    T.cleared()
    _counted_by_every_receiver(T, ("duplicate", "reordered"), "dup/reord")


def _counted_by_every_receiver(T: Trial, reasons: tuple[str, ...], label: str) -> None:
    """Every receiver of every replayed topic counted the ``N_REPLAY`` copies as dropped for one of ``reasons``;
    the live slow streams lost nothing."""
    T.checkpoint()
    for topic in REPLAYED:
        for node in RECEIVERS[topic]:
            T.rose(node, tuple(f"{topic}:{r}" for r in reasons), N_REPLAY, label=f"{topic} {label}")
    T.nothing_lost(SLOW_TOPICS)


@fault("old incarnation copies", "mesh", "a message of the sender's previous process (its incarnation "
       "older), numbered far ahead of the live stream, stamped now: dropped and counted (old_incarnation) by every "
       "receiver; the live stream goes on, nothing of it lost")
def old_incarnation(T: Trial) -> None:
    S = T.sys
    pr = S.probe_of("plant")
    T.mark()
    pr.command("forge", topics=list(REPLAYED), seq_offset=1000, inc_offset=-1, n=N_REPLAY, gap=0.002)
    T.cleared()
    T.note("copies of the latest real messages, incarnation - 1, seq + 1000")
    _counted_by_every_receiver(T, ("old_incarnation",), "old_incarnation")


@fault("backwards clock stamp", "mesh", "stamps are the sender's clock, freshness is judged on the receiver's: "
       "messages stamped an hour back (or ahead) are used like any other, no drop, no safety stop")
def clock_stamp(T: Trial) -> None:
    S = T.sys
    pr = S.probe_of("plant")
    topics = ("plant/odom", "plant/scan", "arm/gripper_ref", "base/cmd_vel")
    T.mark()
    for k, offset in enumerate((-3600.0, 3600.0)):
        pr.command("forge", topics=list(topics), seq=k + 1, sender="clockstep", stamp_offset=offset)
        time.sleep(0.3)
    T.cleared()
    T.note("copies of the latest real messages, sender clockstep, stamps -1 h then +1 h")
    time.sleep(0.8)
    T.checkpoint()
    for topic in topics:
        for node in RECEIVERS[topic]:
            T.unchanged(node, tuple(f"{topic}:{r}" for r in (*DROP_REASONS, *STREAM_DROPS)))
    T.unchanged("base", STALE, tolerate=BACKGROUND_STOPS)
    T.unchanged("arm", ("odom_stale",), tolerate=BACKGROUND_STOPS)


@fault("out-of-range values", "mesh", "valid but absurd values are clamped or refused and counted: torque 1e6 N m "
       "clipped (tau_clipped), 50 m/s limited (cmd_limited), a scan without angular step refused (zero velocity), "
       "q = 100 rad answered by saturated torques; no contact, no joint limit hit")
def out_of_range(T: Trial) -> None:
    S = T.sys
    pr = S.probe_of("plant")
    T.mark()
    for topic in OUT_OF_RANGE:
        scan = topic == "plant/scan"
        pr.command("range", topic=topic, n=100 if scan else 3, gap=0.01)
    T.cleared()
    time.sleep(0.3)
    T.checkpoint()
    for topic, (_fields, (node, counter)) in OUT_OF_RANGE.items():
        if topic != "plant/joint_state":  # the PID saturates all the time anyway: judged by the joint limits
            T.rose(node, counter, 1)
    T.unchanged("plant", ("limit_hits", "numeric_faults"))


# ---------------------------------------------------------------- stale inputs, frozen and killed processes (mesh)

@fault("stale odometry", "mesh", "the odometry stops for 2 s (the plant withholds it, SIGUSR1): arm C = 0 and holds "
       "its pose within 0.5 s; base zero velocity within 1 s, base at rest; both count odom_stale; resumes")
def odom_stale(T: Trial) -> None:
    t0, t1 = _dropout(T, "odom", 2.0)
    t_c0 = T.c_zero(until=t1)  # the hold lasting to the end of the dropout, from which the pose is judged
    T.base_zero()
    T.rest(T.dl.stale + T.dl.settle, until=t1)
    if t_c0 is not None:
        T.holds(t_c0 + 0.1, t1)
    T.checkpoint()
    T.rose("arm", "odom_stale")
    T.rose("base", "odom_stale")
    T.rose("plant", "odom_withheld", 5)
    T.recovered(t1, ("released", "tracking", "active"))
    T.ground_truth_safe(t0, now())


@fault("stale scan", "mesh", "the laser stops for 2 s (SIGUSR2): base: scan stale -> zero velocity within 1 s, base "
       "at rest (counted scan_stale); the arm is not affected; resumes")
def scan_stale(T: Trial) -> None:
    t0, t1 = _dropout(T, "scan", 2.0)
    T.base_zero()
    T.rest(T.dl.stale + T.dl.settle, until=t1)
    T.checkpoint()
    T.rose("base", "scan_stale")
    T.rose("plant", "scan_withheld", 10)
    T.unchanged("arm", ("odom_stale", "joint_state_lost"))
    T.recovered(t1, ("released", "tracking", "active"))
    T.ground_truth_safe(t0, now())


@fault("laser silent 3 s (localisation)", "mesh", "the laser stops for 3 s (SIGUSR2) with the laser localisation "
       "on: the filter coasts on odometry (every estimate fuses no landmark, counted loc_estimates_coast) and "
       "base/pose_est keeps flowing, finite; the base stops on the stale scan (zero velocity within 1 s, at rest, "
       "scan_stale); no contact; once the laser is back the filter fuses landmarks again")
def laser_silent(T: Trial) -> None:
    prm = load(T.sys.scenario).params
    T.require(prm.localisation.landmarks, "the fault scenario has the laser localisation off")
    t0, t1 = _dropout(T, "scan", 3.0)
    T.base_zero()
    T.rest(T.dl.stale + T.dl.settle, until=t1)
    T.checkpoint()
    T.rose("base", "scan_stale")  # (waits for the health after the checkpoint: the estimates are in by then)
    T.rose("plant", "scan_withheld", 25)
    tl = T.sys.probe_of("base").timeline
    # a scan taken just before the injection is fused at the odometry sample after it: judged from then on
    lead = 1.0 / prm.rates.odom_hz + 1.0 / prm.rates.scan_hz + SLACK_S
    period = 1.0 / prm.rates.odom_hz
    during = _sent_between(tl, "est", t0 + lead, t1, "base")
    n_min = int((t1 - t0 - lead) / period * 0.8)
    T.require(len(during) >= n_min, f"{len(during)} estimates while the laser was silent (expected >= {n_min})")
    gaps = [b[0] - a[0] for a, b in zip(during, during[1:])]
    T.require(max(gaps, default=0.0) <= 2 * period + SLACK_S, f"pose_est stopped for {max(gaps, default=0):.2f} s")
    fused = [r["n"] for _, r in during if r["n"] > 0]
    T.require(not fused, f"{len(fused)} estimates fused landmarks while the laser was silent")
    finite = all(math.isfinite(v) for _, r in during for v in (r["x"], r["y"], r["th"], *r["sd"]))
    T.require(finite, "a non-finite estimate")
    T.note(f"{len(during)} estimates while silent, none with a landmark, longest gap {max(gaps, default=0):.2f} s")
    T.rose("base", "loc_estimates_coast", len(during))
    T.unchanged("arm", ("odom_stale", "joint_state_lost", "pose_est_refused", "pose_est_raw"))  # it kept its correction
    T.unchanged("arm", tuple(f"base/pose_est:{r}" for r in DROP_REASONS))
    T.recovered(t1, ("released", "tracking", "active"))
    again: list[float] = []
    end = now() + 3.0
    while not again and now() < end:
        again = [t for t, r in _sent_between(tl, "est", t1, now(), "base") if r["n"] > 0]
        time.sleep(0.1)
    if T.require(bool(again), "the filter fused no landmark in the 3 s after the laser came back and resumed"):
        T.note(f"landmarks fused again {again[0] - t1:.2f} s after the laser came back")
    T.ground_truth_safe(t0, now())


def _sent_between(tl, kind: str, t_from: float, t_to: float, snd: str) -> list[tuple[float, dict]]:
    """(sending time, record) of ``snd``'s records of ``kind`` sent in [t_from, t_to] (the probe's clock)."""
    near = tl.get(kind, since=t_from - 5.0, until=t_to + 5.0, snd=snd)
    return [(t, r) for r, t in zip(near, sent_times(near)) if t_from <= t <= t_to]


@fault("frozen odometry", "mesh", "the plant re-sends one odometry sample, freshly stamped, for 3 s (SIGRTMIN): fresh "
       "but implausible (the pose stands still while the base moves): base zero velocity within odom_frozen_s + an "
       "odometry and a base period, at rest; the arm holds (C = 0); both count odom_frozen; resumes")
def odom_frozen(T: Trial) -> None:
    from sim_plant.node import FREEZE_ODOM_SIGNAL

    prm = load(T.sys.scenario).params
    limit = prm.safety.odom_frozen_s
    t0, t1 = signalled(T, "plant", FREEZE_ODOM_SIGNAL, 3.0)
    T.base_zero(deadline=limit + 1.0 / prm.rates.odom_hz + 1.0 / prm.rates.base_hz)
    T.c_zero(deadline=limit + 1.0 / prm.rates.odom_hz + 1.0 / prm.rates.cart_hz)
    T.rest(limit + T.dl.stale + T.dl.settle, until=t1)
    T.checkpoint()
    T.rose("base", "odom_frozen")
    T.rose("arm", "odom_frozen")
    T.rose("plant", "odom_frozen_sent", 10)
    T.unchanged("arm", ("odom_stale", "joint_state_lost"))
    T.recovered(t1, ("released", "tracking", "active"))
    T.ground_truth_safe(t0, now())


def _dropout(T: Trial, sensor: str, seconds: float) -> tuple[float, float]:
    from sim_plant.node import DROPOUT_SIGNALS

    return signalled(T, "plant", DROPOUT_SIGNALS[sensor], seconds)


@fault("SIGSTOP arm 2 s", "mesh", "frozen arm: plant brakes within 50 ms (50 plant ticks, every one counted) and "
       "holds the base (base_held_for_arm); base: reference stale -> zero velocity, base at rest; after SIGCONT the "
       "arm resumes (its own stall not blamed on its inputs) and answers none of the joint states queued during the "
       "stall (joint_state_late)")
def freeze_arm(T: Trial) -> None:
    t0, t1 = freeze(T, "arm", 2.0)
    _arm_gone(T, t1)
    T.unchanged("arm", ("joint_state_lost",))  # its own 2 s stall is not taken for silent inputs
    T.rose("arm", "joint_state_late")  # the backlog queued during the stall is not answered
    T.recovered(t1, ("released", "tracking", "active"))
    T.ground_truth_safe(t0, now())


def _arm_gone(T: Trial, t1: float) -> None:
    T.brakes()
    T.base_zero()
    T.rest(T.dl.stale + T.dl.settle, until=t1)
    T.checkpoint()
    T.rose("base", "ref_stale")
    T.rose("plant", "base_held_for_arm")  # the watchdog's latch holds the base at once (the drive interlock)


#: [s] the plant's stalls of the matrix: shorter than the base's staleness threshold (0.5 s), past it, past the
#: plant's own base-command timeout (1.5 s)
PLANT_STALLS = (0.2, 1.0, 3.0)
#: the watchdog's trips across the plant's own stall: 0 when the brake requests queued during it are taken first, 1
#: when the burst's ticks reach the watchdog's timeout first; latched, the brakes stay on until a fresh torque
MAX_STALL_TRIPS = 1


def freeze_plant(T: Trial, seconds: float) -> None:
    """SIGSTOP the plant for ``seconds``, then SIGCONT: the arm asks for brakes on the lost joint state; from 0.5 s
    on the base stops on its stale odometry; the plant catches up in fixed steps, and control resumes."""
    t0, t1 = freeze(T, "plant", seconds)
    stale = seconds > load(T.sys.scenario).params.safety.odom_stale_s
    if stale:
        T.base_zero()
    T.checkpoint()
    T.rose("arm", "joint_state_lost")
    if stale:
        T.rose("base", STALE, label="stale inputs")
    # the catch-up burst: the brakes are on through it, by the brake requests queued during the stall or by the
    # watchdog (every tick counted) tripping once, then latched until a fresh torque: at most one trip per stall;
    # the latch holds the base at rest (the drive interlock), so it does not carry the braked arm through the burst
    d = T.deltas("plant", ("watchdog_trips", "torque_stale", "cmd_stale", "base_held_for_arm", "cmd_held"))
    late = T.deltas("arm", ("joint_state_late",))["joint_state_late"]
    T.note(f"plant: watchdog trips {d['watchdog_trips']}, torque_stale +{d['torque_stale']}, "
           f"cmd_stale +{d['cmd_stale']}, base_held_for_arm +{d['base_held_for_arm']}, cmd_held +{d['cmd_held']}; "
           f"arm: joint_state_late +{late}")
    T.require(d["watchdog_trips"] <= MAX_STALL_TRIPS, f"the plant's watchdog tripped {d['watchdog_trips']} times "
              f"across its own stall (at most {MAX_STALL_TRIPS}: the brakes latch until a fresh torque)")
    T.require(d["base_held_for_arm"] >= 1, "the plant did not hold the base while its watchdog had the brakes "
              "latched in the catch-up burst (base_held_for_arm +0)")
    T.recovered(t1, ("released", "tracking", "active"))
    T.plant_time(t0, t1)
    T.ground_truth_safe(t0, now())


def plant_stall(seconds: float) -> str:
    """The row's expectation for a plant stall of ``seconds``."""
    base = ("base: odometry stale -> zero velocity" if seconds > 0.5 else
            "the base node carries on (no input 0.5 s stale)")
    return (f"frozen robot for {seconds:g} s: arm holds then asks for brakes (joint state lost); {base}; after "
            "SIGCONT the plant catches up in fixed steps, its watchdog latches the brakes and holds the base at rest "
            "(base_held_for_arm) until a fresh torque and command, and control resumes; the gripper stays within its "
            "excursion bound")


for _s in PLANT_STALLS:  # the 3 s stall is a long variant: run it by name or with --long
    fault(f"SIGSTOP plant {_s:g} s", "mesh", plant_stall(_s), long=_s > 1.0)(lambda T, s=_s: freeze_plant(T, s))


@fault("SIGSTOP base 2.5 s", "mesh", "frozen base: no command for 3 base periods (1.5 s) -> the plant decelerates the "
       "base to rest (base_cmd_timeouts); after SIGCONT base commands resume")
def freeze_base(T: Trial) -> None:
    t0, t1 = freeze(T, "base", 2.5)
    _base_gone(T, t1)
    T.recovered(t1, ("commanded", "active", "released"))
    T.ground_truth_safe(t0, now())


def _base_gone(T: Trial, t1: float) -> None:
    T.rest(T.dl.base_timeout + T.dl.settle, until=t1)
    T.checkpoint()
    T.rose("plant", "base_cmd_timeouts")


@fault("kill -9 telemetry", "mesh", "control does not depend on telemetry: no safety stop, the reference keeps "
       "moving; the restarted bridge records again (a new .rrd)")
def kill_telemetry(T: Trial) -> None:
    t0, t1 = down(T, "telemetry", 3.0)
    refs = T.sys.probe_of("arm").timeline.get("ref", since=t0, until=t1, snd="arm")
    T.require(len(refs) > 10 and refs[-1]["s"] > refs[0]["s"], "the reference stopped while telemetry was down")
    T.note(f"s advanced {refs[-1]['s'] - refs[0]['s']:.3f} while it was down" if refs else "no reference")
    T.checkpoint()
    T.unchanged("base", STALE, tolerate=BACKGROUND_STOPS)
    T.unchanged("arm", ("odom_stale", "joint_state_lost"), tolerate=BACKGROUND_STOPS)
    T.recovered(t1, ("alive",))
    T.ground_truth_safe(t0, now())


@fault("kill -9 base", "mesh", "base process gone: the plant decelerates the base to rest after 3 base periods; "
       "restarted, it rejoins and commands again")
def kill_base(T: Trial) -> None:
    t0, t1 = down(T, "base", 2.5)
    _base_gone(T, t1)
    T.recovered(t1, ("alive", "commanded", "active"))
    T.ground_truth_safe(t0, now())


@fault("kill -9 plant", "mesh", "robot gone: arm asks for brakes (joint state lost), base: odometry stale -> zero "
       "velocity; restarted (at the scenario's start pose), the arm takes the path up where the gripper now stands "
       "(plant_restart), the base's localisation starts anew at the new robot's odometry (loc_plant_restart) and "
       "control resumes")
def kill_plant(T: Trial) -> None:
    t0, t1 = down(T, "plant", 2.0)
    T.base_zero()
    T.checkpoint()
    T.rose("arm", "joint_state_lost")
    T.rose("base", STALE, label="stale inputs")
    T.recovered(t1, ("alive", "released", "tracking", "active"))
    T.checkpoint()
    T.rose("arm", "plant_restart")
    T.rose("base", "loc_plant_restart")
    T.ground_truth_safe(t0, now())


@fault("kill -9 arm", "mesh", "arm process gone: plant brakes within 50 ms and holds the base (base_held_for_arm); "
       "base: reference stale -> zero velocity, at rest; restarted, it rejoins, releases the brakes and publishes "
       "again, taking the path up where its held gripper stands (s near the path point it had reached, not 0)")
def kill_arm(T: Trial) -> None:
    tl = T.sys.probe_of("arm").timeline
    before = tl.last("ref", snd="arm")
    t0, t1 = down(T, "arm", 2.0)
    _arm_gone(T, t1)
    T.recovered(t1, ("alive", "released", "ref", "commanded"))
    after = tl.get("ref", since=t1, snd="arm")
    if before and after:
        from rt_arm.node import RESUME_TOL

        L = load(T.sys.scenario).path.arc_length
        ds = (after[0]["s"] - before["s"]) * L
        T.note(f"s taken up {ds * 100:+.1f} cm along the path from where it was")
        T.require(abs(ds) <= RESUME_TOL + 0.05, f"the restarted arm took the path up {ds:+.3f} m from where it was")
    T.ground_truth_safe(t0, now())


@fault("path completed after the faults", "mesh", "after every fault above, the system still completes the path "
       "(s = 1) with no contact on the way, and makes progress all along (deploy.report.progress: s never stands "
       "still, the true gripper error never stays large)", long=True)
def completes(T: Trial) -> None:
    from deploy.report.progress import Progress

    t0 = T.mark()
    tl, truth = T.sys.probe_of("arm").timeline, T.truth
    sc = load(T.sys.scenario)
    prog = Progress(sc.path.arc_length, sc.repeat)
    end, fed, tr = t0 + 240.0, t0, None
    while now() < end and not (prog.s_last is not None and prog.s_last >= 1.0):
        time.sleep(0.5)
        refs = [r for r in tl.get("ref", since=fed, snd="arm") if r["t"] > fed]
        trs = truth.get("truth", since=fed - 1.0)
        for r in refs:  # each reference against the latest ground truth before it
            while trs and trs[0]["t"] <= r["t"]:
                tr = trs.pop(0)
            e = math.dist(r["rdg"], tr["rg"]) if tr is not None and "rdg" in r and "rg" in tr else None
            prog.add(r["t"], r["s"], e)
        fed = refs[-1]["t"] if refs else fed
        if prog.longest_stall_s > 2 * prog.stall_max_s:
            break  # deadlocked: waiting longer will not help
    ref = tl.last("ref", snd="arm")
    passed, detail = prog.verdict()
    T.note(f"progress: {detail}")
    T.require(passed is not False, f"progress: {detail}")
    if T.require(bool(ref and ref["done"]), f"path not completed within 240 s (s = {ref and ref['s']})"):
        T.note(f"path completed {now() - t0:.0f} s after the last fault")
    T.ground_truth_safe(t0, now())
