"""A sweep from its plan to its directory: skip the runs already done, hand the others to a backend, write each
as it ends, then results.csv, the variants' statistics (sweep.json) and the figure (sweep.png).

Ctrl-C (KeyboardInterrupt) stops the backend (what is running is terminated or cancelled; it is not recorded),
then results.csv, sweep.json and the figure are written for the runs that are done, and the result says it was
interrupted: DIR is consistent (deploy.sweep.store) and the same command resumes it.
"""

from __future__ import annotations

import json
import signal
import statistics
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from deploy.sweep.plan import RunSpec, variant_label
from deploy.sweep.run import Outcome
from deploy.sweep.stats import VariantStats, variant_stats
from deploy.sweep.store import SweepDir, write_atomic

Columns = Sequence[tuple[str, str, str, float]]


@dataclass
class SweepResult:
    """What a sweep did: the runs planned, skipped (done before), run now, failed now, and the statistics."""

    runs: list[RunSpec]
    skipped: int = 0
    ran: int = 0
    failed: list[tuple[RunSpec, str]] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0  #: [s] from the first run handed out to the last one written
    variants: list[VariantStats] = field(default_factory=list)
    #: run.json "timing" of each run made now, and write_s [s]: writing its directory
    timings: list[dict[str, float]] = field(default_factory=list)
    files: dict[str, Any] = field(default_factory=dict)
    #: whether a run's total_s is its own (the local pool starts each run as it hands it out; a cluster queues)
    overhead_measured: bool = True


def timing_line(res: SweepResult) -> str | None:
    """Where a run's time went, the median over the runs made now: its simulation (the virtual-clock loop), its
    summary (read back from its recording), and the sweep's overhead (the process's start, the outcome's trip
    back, the writing of its directory)."""
    t = [x for x in res.timings if "sim_s" in x]
    if not t:
        return None
    med = {k: statistics.median(x.get(k, 0.0) for x in t) for k in ("sim_s", "summary_s", "process_s", "write_s")}
    head = f"a run (median of {len(t)}): simulation {med['sim_s']:.2f} s, its summary {med['summary_s']:.2f} s"
    if not res.overhead_measured:  # a cluster's tasks wait in its queue: no overhead of a run's own to tell
        return head
    over = med["process_s"] + med["write_s"]
    return (f"{head}, overhead (process start, outcome back, files) {over:.3f} s = "
            f"{100 * over / med['sim_s']:.1f} % of the simulation")


def run_sweep(runs: list[RunSpec], out: SweepDir, backend: Any, columns: Columns, figure: bool = True,
              on_start: Callable[[int, int], None] | None = None,
              on_result: Callable[[RunSpec, Outcome], None] | None = None) -> SweepResult:
    """Run what is not done of ``runs`` on ``backend`` (:mod:`deploy.sweep.backends`) into ``out``."""
    out.prepare()
    todo = [r for r in runs if not out.done(r)]
    res = SweepResult(runs, skipped=len(runs) - len(todo),
                      overhead_measured=getattr(backend, "overhead_measured", False))
    if on_start is not None:
        on_start(len(runs), len(todo))
    t0 = time.perf_counter()
    if todo:
        # Ctrl-C is remembered as well as raised: a KeyboardInterrupt raised inside a finalizer (multiprocessing's
        # close_fds) is swallowed ("Exception ignored"), and the sweep would run on and exit 0
        stop = threading.Event()

        def on_int(_signum: int, _frame: object) -> None:
            stop.set()
            raise KeyboardInterrupt

        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, on_int) if main else None
        try:
            with backend:
                for spec, outcome, total in backend.run(todo):
                    sim = outcome.timing.get("sim_s")
                    run_s = outcome.timing.get("run_s", 0.0)
                    timing = {"total_s": total, "process_s": total - run_s}
                    if sim is not None:
                        timing.update(overhead_s=total - sim, summary_s=run_s - sim)
                    t_write = time.perf_counter()
                    out.write(spec, outcome, timing)
                    res.ran += 1
                    res.timings.append({**outcome.timing, **timing, "write_s": time.perf_counter() - t_write})
                    if not outcome.ok:
                        res.failed.append((spec, outcome.error or "failed"))
                    if on_result is not None:
                        on_result(spec, outcome)
                    if stop.is_set():
                        raise KeyboardInterrupt
        except KeyboardInterrupt:
            res.interrupted = True
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
        res.interrupted = res.interrupted or stop.is_set()
    res.wall_s = time.perf_counter() - t0
    finish(res, out, columns, figure)
    return res


def finish(res: SweepResult, out: SweepDir, columns: Columns, figure: bool = True) -> None:
    """results.csv, the variants' statistics, sweep.json and (``figure``) sweep.png, from what is in ``out``."""
    res.files["results"] = out.write_results(res.runs)
    groups: dict[Any, list[RunSpec]] = {}
    for spec in res.runs:
        groups.setdefault(spec.variant, []).append(spec)
    res.variants = [variant_stats(variant_label(v), [out.summary(s) for s in specs], columns)
                    for v, specs in groups.items()]
    keys = list(dict.fromkeys(k for s in res.runs for k, _ in s.setting))
    named = {s.name: dict(s.fixed) for s in res.runs if s.name}
    plan = {"scenarios": list(dict.fromkeys(s.scenario_name for s in res.runs)),
            **({"plan_variants": named} if named else {}),
            "seeds": list(dict.fromkeys(s.seed for s in res.runs)),
            "overrides": {k: list(dict.fromkeys(t for s in res.runs for kk, t in s.setting if kk == k)) for k in keys},
            "runs": len(res.runs), "columns": [c[0] for c in columns],
            "variants": [v.as_json() for v in res.variants]}
    p = out.root / "sweep.json"
    write_atomic(p, json.dumps(plan, indent=2) + "\n")
    res.files["sweep"] = p
    if figure and any(v.values[c[0]] for v in res.variants for c in columns):
        from deploy.sweep.figure import strip_figure

        res.files["figure"] = strip_figure(res.variants, columns, out.root / "sweep.png")
