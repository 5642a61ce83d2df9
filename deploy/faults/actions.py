"""What a fault does to a process of the running system, for a while: signal it, freeze it (SIGSTOP), kill it
and restart it. Each returns the times of the injection and of the clearing (shared by :mod:`deploy.faults.mesh`
and :mod:`deploy.faults.net`)."""

from __future__ import annotations

import signal
import time

from deploy.faults.check import Trial


def signalled(T: Trial, name: str, on: int, seconds: float, off: int | None = None) -> tuple[float, float]:
    """Signal ``on`` to ``name`` (the injection), wait ``seconds``, then ``off`` (default: ``on`` again, a toggle);
    returns the two times."""
    t0 = T.mark(T.sys.signal(name, on))
    time.sleep(seconds)
    return t0, T.cleared(T.sys.signal(name, on if off is None else off))


def freeze(T: Trial, name: str, seconds: float) -> tuple[float, float]:
    """SIGSTOP ``name`` for ``seconds``, then SIGCONT."""
    return signalled(T, name, signal.SIGSTOP, seconds, signal.SIGCONT)


def down(T: Trial, name: str, seconds: float) -> tuple[float, float]:
    """Kill ``name`` (kill -9), wait ``seconds``, restart it."""
    t0 = T.mark(T.sys.kill(name))
    time.sleep(seconds)
    return t0, T.cleared(T.sys.restart(name))
