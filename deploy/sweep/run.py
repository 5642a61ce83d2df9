"""One run of a sweep, as a worker executes it: the scenario built from its mapping, then the one in-process
code path of ``remanip simulate`` (:func:`deploy.simulate.simulate`), recorded into a scratch directory whose
summary (and, with ``--record``, files) travel back to the sweep (a worker may be another machine).

Importing this module imports everything a run needs, so a process pool that preloads it starts each run's
process with no imports left to do (:mod:`deploy.sweep.backends`).
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import deploy.report.summary  # noqa: F401  (loaded here: a preloading pool then has nothing left to import)
import deploy.telemetry.bridge  # noqa: F401
from deploy.simulate import simulate
from deploy.sweep.plan import RunSpec

#: the files a recorded run keeps (besides summary.json)
RECORD_FILES = ("telemetry.rrd", "scenario.json")


@dataclass
class Outcome:
    """What a run sends back: its summary (None if it failed), its error, its files, and where the time went."""

    run_id: str
    ok: bool
    summary: dict[str, Any] | None = None
    error: str | None = None  #: one line: the exception's type and message
    detail: str | None = None  #: the traceback
    files: dict[str, bytes] = field(default_factory=dict)
    #: [s] worker side: sim_s = simulate's own loop (SimResult.wall_s), run_s = all of execute() (building the
    #: scenario, the loop, reading the recording back into the summary), cpu_s = the CPU time of execute() (all
    #: threads of the process: run_s well above it means the run waited for a core), started = time.time() at
    #: its start
    timing: dict[str, float] = field(default_factory=dict)
    host: str = ""
    pid: int = 0


def execute(spec: RunSpec) -> Outcome:
    """Run ``spec``; every error of the run is caught and returned (a failed run never stops a sweep)."""
    started, t0, cpu0 = time.time(), time.perf_counter(), time.process_time()
    out = Outcome(spec.run_id, ok=False, host=socket.gethostname(), pid=os.getpid())
    try:
        sc = spec.build()
        with tempfile.TemporaryDirectory(prefix="remanip-sweep-") as tmp:
            run_dir = Path(tmp) / "run"
            res = simulate(sc, record=run_dir)
            out.summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
            if spec.record:
                out.files = {n: (run_dir / n).read_bytes() for n in RECORD_FILES if (run_dir / n).exists()}
        out.ok = True
        out.timing["sim_s"] = res.wall_s
    except Exception as e:  # noqa: BLE001 - a run's failure is data: recorded, and the sweep goes on
        out.error = f"{type(e).__name__}: {e}".splitlines()[0]
        out.detail = traceback.format_exc()
    out.timing["run_s"] = time.perf_counter() - t0
    out.timing["cpu_s"] = time.process_time() - cpu0
    out.timing["started"] = started
    return out
