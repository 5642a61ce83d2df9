"""Process set-up for the real-time arm loop (docs/design.md, "Rates and loops").

:func:`apply_realtime` asks the kernel, step by step, for what a 1 kHz loop in Python wants:

1. CPU affinity (``os.sched_setaffinity``): pin the process to ``cpus``;
2. SCHED_FIFO at ``priority`` (``os.sched_setscheduler``): the loop pre-empts ordinary processes;
3. ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through libc: no page faults in the loop.

Each step that is not permitted (no privilege, impossible request, not Linux) yields one clear
notice and the rest still runs: the loop works without any of them, only with more jitter.

The garbage collector is not handled here: :func:`common.node.run_wall` (``gc_in_slack=True``)
already collects, freezes and disables the cyclic collector before the loop and runs young-generation
collections only in slack (>= 2 ms before the next deadline). Run the node with it.

Caution: SCHED_FIFO on a 2-core machine lets a spinning loop starve ordinary processes; the kernel's
RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) is the backstop. ``run_wall``
only spins the last 0.2 ms before each deadline.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os

log = logging.getLogger("remanip.rt_arm")

MCL_CURRENT = 1
MCL_FUTURE = 2


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


def set_affinity(cpus: tuple[int, ...] | list[int] | set[int]) -> str | None:
    """Pin this process to ``cpus``; returns a notice on failure, None on success."""
    if not hasattr(os, "sched_setaffinity"):
        return "CPU affinity: not supported on this platform; running on any CPU"
    want = set(int(c) for c in cpus)
    if not want:
        return "CPU affinity: empty CPU set requested; running on any CPU"
    try:
        os.sched_setaffinity(0, want)
    except (OSError, ValueError) as e:
        have = sorted(os.sched_getaffinity(0))
        return f"CPU affinity: cannot pin to CPUs {sorted(want)} ({e}); running on CPUs {have}"
    return None


def set_fifo(priority: int) -> str | None:
    """Switch this process to SCHED_FIFO at ``priority``; returns a notice on failure, None on success."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO: not supported on this platform; running under the default scheduler"
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        return f"SCHED_FIFO: priority {priority} outside [{lo}, {hi}]; running under the default scheduler"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        return (f"SCHED_FIFO: not permitted at priority {priority} ({e.strerror}; needs CAP_SYS_NICE or an "
                "rtprio limit); running under the default scheduler")
    return None


def lock_memory() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE); returns a notice on failure, None on success."""
    libc = _libc()
    if libc is None or not hasattr(libc, "mlockall"):
        return "mlockall: libc not found; memory stays pageable"
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return (f"mlockall: refused ({os.strerror(err)}; needs CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK); "
                "memory stays pageable")
    return None


def apply_realtime(priority: int | None = None, cpus: tuple[int, ...] | list[int] | None = None,
                   lock_memory: bool = True, warn: bool = True) -> list[str]:
    """Apply affinity, SCHED_FIFO and mlockall as requested; returns the notices (empty: all granted).

    Affinity goes first so a FIFO process never spins on a CPU it was not meant to have. With ``warn``
    each notice is also logged once as a warning on ``remanip.rt_arm``.
    """
    notices: list[str] = []
    if cpus is not None:
        n = set_affinity(cpus)
        if n:
            notices.append(n)
    if priority is not None:
        n = set_fifo(priority)
        if n:
            notices.append(n)
    if lock_memory:
        n = _lock()
        if n:
            notices.append(n)
    if warn:
        for n in notices:
            log.warning("%s", n)
    return notices


_lock = lock_memory  # the parameter of apply_realtime shadows the function's name


def current_state() -> dict[str, object]:
    """What the process has now: scheduler policy name, priority, CPUs (for health and notices)."""
    out: dict[str, object] = {}
    if hasattr(os, "sched_getscheduler"):
        pol = os.sched_getscheduler(0)
        names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
        out["policy"] = names.get(pol, str(pol))
        out["priority"] = os.sched_getparam(0).sched_priority
    if hasattr(os, "sched_getaffinity"):
        out["cpus"] = sorted(os.sched_getaffinity(0))
    return out
