"""What a soak run measured, as a report and a table (the figures behind ``remanip soak``;
see :mod:`deploy.soak.runner`).

:func:`analyse` turns what the :class:`~deploy.soak.runner.Watcher` kept (health of every node, CPU / RSS samples),
the launcher's outcome and the floors into one JSON-able report: per task lateness (steady window) and
execution time, the arm-plant loop latency, loss per topic and receiver, CPU and RSS per process over time,
the floors, the checks (pass/fail) and the targets (ratios to the floors). :func:`table` prints it.
"""

from __future__ import annotations

from bisect import bisect_left

from common.stats import EDGES, Histogram
from common.topics import in_use
from deploy.report import excursion as ex
from deploy.run.floors import merge
from deploy.soak.checks import (
    CHECKS,
    HEALTH_GAP_MAX_S,
    LOSS_MAX,
    RECEIVERS,
    RSS_GROWTH_MAX_MB,
    TARGETS,
    TELEMETRY_RECEIVES,
)
from deploy.soak.figures import TARGETS_15, figures

KHZ_PERIOD = 1e-3  #: [s] the period of the tasks the lateness target applies to
#: [-] a check: each receiver accepts at least 80 % of the rate its sender publishes (a stream that stops shows
#: near 0 %; health arriving late under load blurs the rates by some per cent)
DELIVERY_SLACK = 0.2
DELIVERY_MIN_MSGS = 100  #: [-] streams with fewer messages in the window are not rate-checked (quantisation)


def window_hist(last: dict, first: dict | None, key: str, max_key: str) -> Histogram:
    """The histogram of the steady window: ``last``'s bins minus ``first``'s (None: from the start)."""
    h = Histogram()
    b1 = last.get(key) or [0] * len(h.counts)
    b0 = (first.get(key) if first else None) or [0] * len(b1)
    h.counts = [max(0, a - b) for a, b in zip(b1, b0)]
    h.n = sum(h.counts)
    top = max((i for i, c in enumerate(h.counts) if c), default=None)
    whole_max = float(last.get(max_key, 0.0))
    h.max = whole_max if top is None or top >= len(EDGES) else min(whole_max, EDGES[top])
    return h


#: [-] the loop latency's tail is shown from the first bin edge at or above this many ping-pong medians (a joint
#: state that waited for a slower task of the arm or the plant; the median loop is about 2)
TAIL_FROM = 2.5


def tail_shares(counts: list[int], from_s: float, edges: int = 4) -> list[tuple[float, float]]:
    """``(edge [s], share of the samples >= edge)`` for ``edges`` bin edges of common.stats from the first at or
    above ``from_s`` (exact at an edge: the bins below it end there); empty without samples."""
    h = Histogram()
    h.merge(counts)
    k = bisect_left(EDGES, from_s)
    return [(EDGES[j], h.share_from(EDGES[j])) for j in range(k, min(k + edges, len(EDGES)))] if h.n else []


def _pcts(h) -> dict:
    return {"n": h.n, "p50": h.quantile(0.5), "p99": h.quantile(0.99), "p999": h.quantile(0.999), "max": h.max}


def task_rows(watcher) -> dict[str, dict]:
    """``"<node>/<task>"`` -> figures of the steady window (periodic), counts (message-triggered) or histogram."""
    rows: dict[str, dict] = {}
    for node in watcher.nodes:
        last = watcher.last.get(node)
        if last is None:
            continue
        first = watcher.first.get(node)
        for name, d in last["tasks"].items():
            if not isinstance(d, dict):
                continue
            f = first["tasks"].get(name) if first else None
            if "late_hist" in d:
                ex = {"exec_p50": d.get("exec_p50"), "exec_p99": d.get("exec_p99"), "exec_max": d.get("exec_max")}
                if d.get("trigger") == "message":
                    rows[f"{node}/{name}"] = {"kind": "message", "n": d["n"] - (f["n"] if f else 0), **ex}
                    continue
                h = window_hist(d, f, "late_hist", "late_max")
                over = d["overruns"] - (f["overruns"] if f else 0)
                lat = {f"late_{k}": v for k, v in _pcts(h).items() if k != "n"}
                rows[f"{node}/{name}"] = {"kind": "periodic", "period": d["period"],
                                          "catch_up": bool(d.get("catch_up")), "n": h.n, **lat,
                                          "overruns": over, "overrun_ratio": over / h.n if h.n else None,
                                          "skipped": d["skipped"] - (f["skipped"] if f else 0), **ex}
            elif "hist" in d:
                h = window_hist(d, f, "hist", "max")
                rows[f"{node}/{name}"] = {"kind": "histogram", **_pcts(h), "hist": h.counts}  # the window's bins
    return rows


def _rate(watcher, node: str, key: str) -> tuple[float, int] | None:
    """(messages per second, messages) of the counter ``key`` of ``node`` over the window, timed by the
    arrival of its health here (one clock for every node: the rates of sender and receiver compare)."""
    first, last = watcher.first.get(node), watcher.last.get(node)
    if not first or not last or last["t"] <= first["t"] or key not in last["counters"]:
        return None
    n = last["counters"][key] - first["counters"].get(key, 0)
    return n / (last["t"] - first["t"]), n


def loss_rows(watcher, soak_counts: dict[str, int], params) -> list[dict]:
    """Per topic the run publishes (``common.topics.in_use`` with the scenario's ``params``) and receiver: sent (by
    the sender), missed (seq gaps at the receiver), dropped (by reason), and ``delivered``: the receiver's rate of
    accepted messages over the sender's rate in the window (a stream that stopped altogether has no gaps to count:
    this shows it). A topic switched on whose sender reports nothing sent is a row too, and fails the check."""
    counters = {n: h["counters"] for n, h in watcher.last.items()}
    rows = []
    for topic, receivers in RECEIVERS.items():
        sender = topic.split("/")[0]
        if sender not in watcher.nodes:
            continue
        if not in_use(topic, params):
            continue  # switched off in this run's scenario (e.g. base/pose_est without [localisation] landmarks)
        sent = counters.get(sender, {}).get(f"{topic}:sent")
        who = {n for n in receivers if n in watcher.nodes} | {n for n, c in counters.items() if f"{topic}:missed" in c}
        if "telemetry" in counters and topic in TELEMETRY_RECEIVES:
            who.add("telemetry")
        for r in sorted(who):
            c = counters.get(r, {})
            missed = c.get(f"{topic}:missed", 0)
            drops = {k.split(":", 1)[1]: v for k, v in c.items()
                     if k.startswith(f"{topic}:") and k.split(":", 1)[1] not in ("sent", "missed", "received")}
            tx, rx = _rate(watcher, sender, f"{topic}:sent"), _rate(watcher, r, f"{topic}:received")
            # a receiver with no received count got nothing: delivered 0
            delivered = (rx[0] if rx else 0.0) / tx[0] if tx and tx[1] >= DELIVERY_MIN_MSGS and tx[0] > 0 else None
            rows.append({"topic": topic, "sender": sender, "receiver": r, "sent": sent, "missed": missed,
                         "dropped": drops, "ratio": missed / sent if sent else None, "delivered": delivered,
                         "received": c.get(f"{topic}:received", 0)})
    for node in watcher.nodes:  # the soak's own view of health
        sent = counters.get(node, {}).get(f"{node}/health:sent")
        missed = soak_counts.get(f"{node}/health:missed", 0)
        rows.append({"topic": f"{node}/health", "sender": node, "receiver": "soak", "sent": sent, "missed": missed,
                     "dropped": {}, "ratio": missed / sent if sent else None, "delivered": None,
                     "received": soak_counts.get(f"{node}/health:received", 0)})
    return rows


def process_rows(watcher) -> dict[str, dict]:
    """Per process: mean and peak CPU [% of one core] over the window, RSS [MB] at warm-up end / end / peak."""
    out = {}
    for name, rows in watcher.procs.items():
        win = watcher.cpu_window.get(name)
        in_win = [r for r in rows if r[0] >= watcher.warmup_s]
        mean = 100.0 * (win[3] - win[1]) / (win[2] - win[0]) if win and win[2] > win[0] else None
        rss_end = rows[-1][2] if rows else None
        warm = watcher.rss_warm.get(name)
        out[name] = {"cpu_mean": mean, "cpu_max": max((r[1] for r in in_win), default=None),
                     "rss_warm_mb": warm, "rss_end_mb": rss_end, "rss_max_mb": max((r[2] for r in rows), default=None),
                     "rss_growth_mb": rss_end - warm if warm is not None and rss_end is not None else None,
                     "series": [r[:3] for r in rows]}
    return out


def real_time_ratio(watcher) -> float | None:
    """Plant time over wall time in the window: step ticks done (catch-up included) x dt / health stamp span."""
    first, last = watcher.first.get("plant"), watcher.last.get("plant")
    if not first or first is last:
        return None
    s0, s1 = first["tasks"].get("step"), last["tasks"].get("step")
    span = last["stamp"] - first["stamp"]
    return (s1["n"] - s0["n"]) * s1["period"] / span if s0 and s1 and span > 0 else None


def analyse(opts, sc, watcher, outcome, children: dict, floors: dict, t_end: float, soak_counts: dict) -> dict:
    tasks = task_rows(watcher)
    loss = loss_rows(watcher, soak_counts, sc.params)
    procs = process_rows(watcher)
    system = [n for n in watcher.nodes if n in procs]
    fl = {"loop": merge(floors["loop"], "task") if floors["loop"] else None,
          "loop_catch_up": merge(floors["loop"], "task_catch_up") if floors["loop"] else None,
          "pingpong": merge(floors["pingpong"], "rtt") if floors["pingpong"] else None, "runs": floors}
    rtr = real_time_ratio(watcher)
    cpu_total = sum(procs[n]["cpu_mean"] or 0.0 for n in system)

    checks: dict[str, dict] = {}

    def check(name: str, bad: list[str]) -> None:
        checks[name] = {"passed": not bad, "rule": CHECKS[name], "detail": "; ".join(bad) or "ok"}

    check("processes", [f"launcher: {outcome.reason} (exit {outcome.code})"] * (outcome.code != 0)
          + [f"{n}: status {c['returncode']}, {c['restarts']} restarts{', killed' if c['killed'] else ''}"
             for n, c in children.items() if c["returncode"] != 0 or c["restarts"] or c["killed"]])
    check("health", [f"{n}: no health" for n in watcher.nodes if n not in watcher.last]
          + [f"{n}: none after warm-up" for n in watcher.nodes if n in watcher.last and n not in watcher.first]
          + [f"{n}: last health {t_end - h['t']:.1f} s before the end" for n, h in watcher.last.items()
             if t_end - h["t"] > HEALTH_GAP_MAX_S])
    check("statistics", [f"{k}: no ticks in the window" for k, r in tasks.items() if r["kind"] == "periodic"
                         and not r["n"]]
          + [f"{k}: no execution times" for k, r in tasks.items() if r["kind"] != "histogram"
             and r.get("exec_p50") is None]
          + ["plant/loop_latency: empty" for _ in range(1) if not tasks.get("plant/loop_latency", {}).get("n")])
    check("loss", [f"{r['topic']} -> {r['receiver']}: {r['missed']} of {r['sent']} missed" for r in loss
                   if r["ratio"] is not None and r["ratio"] > LOSS_MAX]
          + [f"{r['topic']} -> {r['receiver']}: received at {100 * r['delivered']:.0f} % of the rate sent" for r in loss
             if r["delivered"] is not None and r["delivered"] < 1.0 - DELIVERY_SLACK]
          + [f"{r['topic']}: no sent count from {r['sender']}" for r in loss if r["sent"] is None])
    check("rss", [f"{n}: +{procs[n]['rss_growth_mb']:.1f} MB" for n in system
                  if (procs[n]["rss_growth_mb"] or 0.0) > RSS_GROWTH_MAX_MB]
          + [f"{n}: no RSS samples after warm-up" for n in system if procs[n]["rss_growth_mb"] is None])

    prog = progress_rows(watcher)
    checks["progress"] = {"passed": prog["passed"], "rule": CHECKS["progress"], "detail": prog["detail"]}
    exc = excursion_rows(watcher, sc.params)
    checks["excursion"] = {"passed": exc["passed"], "rule": CHECKS["excursion"], "detail": exc["detail"]}

    targets: dict[str, dict] = {}

    def target(name: str, value: float | None, limit: float, below: bool = True, what: str = "") -> None:
        met = None if value is None else (value <= limit if below else value >= limit)
        targets[name] = {"value": value, "limit": limit, "met": met, "rule": what or TARGETS[name.split(":")[0]]}

    for k, r in tasks.items():
        if r["kind"] == "periodic" and abs(r["period"] - KHZ_PERIOD) < 1e-9:
            f = floor_of(r, fl)
            target(f"lateness:{k}", r["late_p99"] / f["p99"] if f and f["p99"] else None, 1.5)
    ll, pp = tasks.get("plant/loop_latency"), fl["pingpong"]
    target("loop_latency", ll["p50"] / pp["p50"] if ll and pp and pp["p50"] and ll["n"] else None, 1.5)
    target("cpu", cpu_total / 100.0 if system else None, 1.0)
    target("real_time", rtr, 0.99, below=False)
    figs = figures(tasks, procs, fl, rtr)
    for name, (key, limit, scale, rule) in TARGETS_15.items():
        target(name, figs[key] * scale if figs[key] is not None else None, limit, what=rule)
    return {"figures": figs, "scenario": sc.name, "repeat": sc.repeat, "duration": opts.duration,
            "window_s": t_end - opts.warmup_s,
            "outcome": {"code": outcome.code, "reason": outcome.reason, "wall_s": outcome.wall_s},
            "children": children, "tasks": tasks, "loss": loss, "processes": procs, "cpu_total": cpu_total,
            "real_time_ratio": rtr, "floors": fl, "checks": checks, "targets": targets,
            "counters": {n: h["counters"] for n, h in watcher.last.items()}, "progress": prog, "excursion": exc,
            "gc_old": gc_rows(watcher),
            "passed": verdict(checks),
            "not_checked": [k for k, c in checks.items() if c["passed"] is None],
            "health_series": watcher.series}


# ---------------------------------------------------------------- the table

#: arm counters of IK refusals (rt_arm.node: ik_<status> for every set-point the IK did not give as asked)
IK_REFUSALS = ("ik_failed", "ik_jump")


def verdict(checks: dict[str, dict]) -> bool | None:
    """The soak's verdict: False if any check failed; None (not passed) if none failed but one was not checked (a
    run too short for the progress window, say): a soak passes only on what it checked; True otherwise."""
    states = [c["passed"] for c in checks.values()]
    return False if False in states else None if None in states else True


def progress_rows(watcher) -> dict:
    """The progress check's figures: laps, the verdict of :class:`~deploy.report.progress.Progress`, IK refusals per
    lap, ik_blocked episodes and reseeds (arm), watchdog trips (plant), over the whole run (counters are cumulative).
    """
    p = getattr(watcher, "progress", None)
    if p is None:
        return {"passed": None, "detail": "not checked: the soak did not watch the gripper reference", "laps": None}
    out = p.summary()
    arm = (watcher.last.get("arm") or {}).get("counters", {})
    plant = (watcher.last.get("plant") or {}).get("counters", {})
    refused = sum(int(arm.get(k, 0)) for k in IK_REFUSALS) if arm else None
    out.update(ik_refused=refused, ik_refused_per_lap=refused / out["laps"] if refused is not None and out["laps"]
               else None, ik_blocked=arm.get("ik_blocked"), reseed=arm.get("reseed"), arm_laps=arm.get("laps"),
               watchdog_trips=plant.get("watchdog_trips"), series=getattr(watcher, "progress_series", []))
    return out


def excursion_rows(watcher, params) -> dict:
    """The excursion check: per minute of the run, the gripper's largest excursion and its z part against the bound
    (:func:`deploy.report.excursion.bound`: the steady error is the median error of the whole window, the base's
    speed the largest true speed of that minute). A minute beyond its bound fails the check; a minute of the window
    without one paired sample, or a soak that did not watch the gripper, is not checked."""
    m = getattr(watcher, "excursion", None)
    if m is None:
        return {"passed": None, "detail": "not checked: the soak did not watch the gripper", "minutes": []}
    if not m.errors:
        return {"passed": None, "detail": "not checked: no ground truth paired with a gripper reference",
                "minutes": []}
    e_ss, e_ss_z = ex.median(m.errors), ex.median(m.errors_z)
    rows, bad = [], []
    for k in sorted(m.minutes):
        mk = m.minutes[k]
        b = ex.bound(params, e_ss, e_ss_z, mk["v"])
        ok = mk["e"] <= b.total and mk["e_z"] <= b.z
        rows.append({"minute": k, "e": mk["e"], "e_z": mk["e_z"], "v": mk["v"], "n": mk["n"], "bound": b.total,
                     "bound_z": b.z, "passed": ok})
        if not ok:
            bad.append(f"minute {k}: {mk['e']:.3f} m (z {mk['e_z']:.3f} m) > bound {b.total:.3f} m (z {b.z:.3f} m)")
    seen = {r["minute"] for r in rows}
    gaps = [k for k in range(min(seen), max(seen) + 1) if k not in seen]
    worst = max(rows, key=lambda r: r["e"])
    detail = "; ".join(bad) or (f"largest {worst['e']:.3f} m (z {max(r['e_z'] for r in rows):.3f} m) in minute "
                                f"{worst['minute']}, bound {worst['bound']:.3f} m; steady {e_ss:.4f} m")
    if gaps and not bad:
        detail = f"not checked: no paired sample in minute(s) {gaps}; {detail}"
    return {"passed": False if bad else None if gaps else True, "detail": detail, "steady": e_ss,
            "steady_z": e_ss_z, "minutes": rows}


def gc_rows(watcher) -> dict[str, dict]:
    """Per node: objects in the old garbage-collector generations (health ``gc_gen1`` + ``gc_gen2``, reported by
    nodes run with the start-up heap frozen) at warm-up end and at the end; None where not reported."""
    out = {}
    for n in watcher.nodes:
        c0 = (watcher.first.get(n) or {}).get("counters", {})
        c1 = (watcher.last.get(n) or {}).get("counters", {})
        a = c0.get("gc_gen1", 0) + c0.get("gc_gen2", 0) if "gc_gen1" in c0 else None
        b = c1.get("gc_gen1", 0) + c1.get("gc_gen2", 0) if "gc_gen1" in c1 else None
        out[n] = {"warm": a, "end": b, "growth": b - a if a is not None and b is not None else None,
                  "collector": {k: v for k, v in c1.items() if k.startswith(("gc_runs_", "gc_late_", "gc_max_us_"))}}
    return out


def floor_of(task: dict, floors: dict) -> dict | None:
    """The bare-loop floor a periodic task compares with: the catch-up view for a catch-up task (the plant's step)."""
    return floors["loop_catch_up"] if task.get("catch_up") else floors["loop"]


def _us(x: float | None) -> str:
    return f"{1e6 * x:9.0f}" if x is not None else f"{'-':>9s}"


def _ratio(x: float | None) -> str:
    return f"{x:6.2f}x" if x is not None else "     - "


def table(rep: dict) -> str:
    """The soak report as text: tasks, loop latency, loss, processes, floors, checks, targets."""
    L: list[str] = []
    fl = rep["floors"]
    opts = rep["options"]
    L.append(f"soak: scenario {rep['scenario']}, {rep['duration']:g} s, window {rep['window_s']:.0f} s after "
             f"{opts['warmup_s']:g} s warm-up; load average {rep['environment']['load_before'][0]:.2f} before, "
             f"{rep['environment']['load_after'][0]:.2f} after; {rep['outcome']['reason']}; "
             f"{'--rt' if opts.get('rt') else '--no-rt'}")
    L.append(f"\n{'task lateness [us]':28s}{'p50':>9s}{'p99':>9s}{'p99.9':>9s}{'max':>9s}{'overrun':>9s}"
             f"{'exec p50':>9s}{'exec p99':>9s}{'p99/floor':>10s}")
    for k, r in rep["tasks"].items():
        if r["kind"] == "periodic":
            f = floor_of(r, fl)
            ratio = r["late_p99"] / f["p99"] if f and f["p99"] else None
            over = f"{100 * r['overrun_ratio']:8.3f}%" if r["overrun_ratio"] is not None else f"{'-':>9s}"
            L.append(f"  {k:26s}{_us(r['late_p50'])}{_us(r['late_p99'])}{_us(r['late_p999'])}{_us(r['late_max'])}"
                     f"{over}{_us(r['exec_p50'])}{_us(r['exec_p99'])}  {_ratio(ratio)}")
        elif r["kind"] == "message":
            L.append(f"  {k:26s}{'(on message: no deadline)':45s}{_us(r['exec_p50'])}{_us(r['exec_p99'])}"
                     f"   n {r['n']}")
    if fl["loop"]:
        for name, f in (("floor: bare 1 kHz loop", fl["loop"]), ("  catch-up view (*)", fl["loop_catch_up"])):
            L.append(f"  {name:26s}{_us(f['p50'])}{_us(f['p99'])}{_us(f['p999'])}{_us(f['max'])}")
        L.append("  (*) the floor of catch-up tasks (plant/step): missed deadlines count, as if run back to back")
    L.append(f"\n{'histograms [us]':28s}{'p50':>9s}{'p99':>9s}{'p99.9':>9s}{'max':>9s}{'n':>9s}{'p50/floor':>10s}")
    pp = fl["pingpong"]
    for k, r in rep["tasks"].items():
        if r["kind"] == "histogram":
            ratio = r["p50"] / pp["p50"] if k == "plant/loop_latency" and pp and pp["p50"] else None
            L.append(f"  {k:26s}{_us(r['p50'])}{_us(r['p99'])}{_us(r['p999'])}{_us(r['max'])}{r['n']:9d}"
                     f"  {_ratio(ratio) if ratio is not None else ''}")
    if pp:
        L.append(f"  {'floor: zenoh ping-pong':26s}{_us(pp['p50'])}{_us(pp['p99'])}{_us(pp['p999'])}{_us(pp['max'])}"
                 f"{pp['n']:9d}")
    ll = rep["tasks"].get("plant/loop_latency")
    if ll and ll.get("hist") and pp and pp["p50"]:
        L.append("  loop latency tail, share of the joint states: " + ", ".join(
            f">= {1e6 * e:.0f} us {100 * x:.2f} %" for e, x in tail_shares(ll["hist"], TAIL_FROM * pp["p50"])))
    L.append(f"\n{'loss: topic -> receiver':40s}{'sent':>9s}{'missed':>8s}{'ratio':>10s}{'delivered':>10s}  dropped")
    for r in rep["loss"]:
        ratio = f"{r['ratio']:10.2e}" if r["ratio"] is not None else f"{'-':>10s}"
        sent = f"{r['sent']:9d}" if r["sent"] is not None else f"{'-':>9s}"
        dlv = f"{100 * r['delivered']:9.1f}%" if r.get("delivered") is not None else f"{'-':>10s}"
        drops = ", ".join(f"{k} {v}" for k, v in r["dropped"].items()) or "-"
        L.append(f"  {r['topic'] + ' -> ' + r['receiver']:38s}{sent}{r['missed']:8d}{ratio}{dlv}  {drops}")
    L.append(f"\n{'process':12s}{'CPU mean':>10s}{'CPU max':>9s}{'RSS warm':>10s}{'RSS end':>9s}{'growth':>9s}"
             "   [% of one core, MB]")
    for n, p in rep["processes"].items():
        def f(x, w=9, d=1):
            return f"{x:{w}.{d}f}" if x is not None else f"{'-':>{w}s}"
        L.append(f"  {n:10s}{f(p['cpu_mean'], 10)}{f(p['cpu_max'])}{f(p['rss_warm_mb'], 10)}{f(p['rss_end_mb'])}"
                 f"{f(p['rss_growth_mb'], 9, 2)}")
    tele = " + telemetry" if "telemetry" in rep["children"] else ""
    L.append(f"  {'system':10s}{rep['cpu_total']:10.1f}   (plant + arm + base{tele})")
    pr = rep.get("progress") or {}
    if pr.get("laps") is not None:
        per = pr.get("ik_refused_per_lap")
        L.append(f"\nprogress: {pr['laps']} laps (arm counts {pr.get('arm_laps')}), IK refusals "
                 f"{pr.get('ik_refused')} ({f'{per:.1f}' if per is not None else '-'} per lap), ik_blocked "
                 f"{pr.get('ik_blocked')}, reseed {pr.get('reseed')}, watchdog trips {pr.get('watchdog_trips')}")
    exc = rep.get("excursion") or {}
    if exc.get("minutes"):
        L.append("gripper excursion per minute [m] (bound): " + ", ".join(
            f"{r['minute']}: {r['e']:.3f} z {r['e_z']:.3f} ({r['bound']:.3f}, z {r['bound_z']:.3f})"
            + ("" if r["passed"] else " FAIL") for r in exc["minutes"]))
    gco = rep.get("gc_old") or {}
    if gco:
        L.append("gc old generations [objects, warm-up end -> end]: " + ", ".join(
            f"{n} {g['warm']} -> {g['end']}" if g["growth"] is not None else f"{n} not reported"
            for n, g in gco.items()))
        col = {n: g.get("collector") or {} for n, g in gco.items()}
        if any(col.values()):
            L.append("gc in slack [collections of gen 0/1/2, of them late, longest us]: " + ", ".join(
                f"{n} " + "/".join(str(c.get(f"gc_runs_{k}", "-")) for k in range(3)) + ", late "
                + "/".join(str(c.get(f"gc_late_{k}", "-")) for k in range(3)) + ", "
                + "/".join(str(c.get(f"gc_max_us_{k}", "-")) for k in range(3))
                for n, c in col.items() if c))
    L.append("\nchecks")
    for k, c in rep["checks"].items():
        st = {True: "PASS", False: "FAIL", None: "NOT CHECKED"}[c["passed"]]
        L.append(f"  {st}  {k:11s} {c['rule']}: {c['detail']}")
    L.append("targets (reported, not checked)")
    for k, t in rep["targets"].items():
        met = {True: "met   ", False: "missed", None: "n/a   "}[t["met"]]
        v = f"{t['value']:.2f}" if t["value"] is not None else "-"
        L.append(f"  {met} {k:28s} {v:>6s} (limit {t['limit']:g}): {t['rule']}")
    nc = rep.get("not_checked") or []
    if rep["passed"] is None:
        L.append(f"\nsoak NOT PASSED: no check failed, but not checked: {', '.join(nc)}")
    else:
        L.append(f"\nsoak {'PASSED' if rep['passed'] else 'FAILED'}"
                 + (f" (not checked: {', '.join(nc)})" if nc else ""))
    return "\n".join(L)
