"""How old the arm's inputs are, without blaming the sender for the receiver's own stalls (docs/design.md, "Safety
behaviour"), and which joint states arrive too late to answer.

- :class:`OwnStalls`: this node's own stalls, each the lateness of one of its ticks beyond tolerance, kept with
  the time it was detected.
- :class:`Freshness`: the age of an input slot minus the own stall time detected after that input was received.
  Crediting by *reception time* matters: a joint state received just before the process froze (SIGSTOP, a
  scheduler stall) is as old as the freeze when the first tick after it looks, and the freeze is the receiver's
  own; one received after the stall was detected gets no credit.
- :class:`Transit`: how late a message arrives relative to the quickest transit seen from its sender
  (``t_rx - stamp`` minus the least such value): the backlog a frozen receiver finds queued when it resumes is
  seconds late although it arrives now, and a torque computed for a state that old is wrong for the arm's present
  motion (the plant's watchdog braked meanwhile).
"""

from __future__ import annotations

import collections

from common.bus import Slot

#: [s/s] how fast the least transit is let creep up (clock drift between two hosts, 100 ppm)
DRIFT = 1e-4


class OwnStalls:
    """The receiver's own stalls [s]: ``total`` so far, and ``since(t)``, the part detected after ``t``."""

    __slots__ = ("total", "_hist")

    def __init__(self, keep: int = 64) -> None:
        self.total = 0.0
        self._hist: collections.deque[tuple[float, float]] = collections.deque(maxlen=keep)  # (t detected, before)

    def add(self, t_detected: float, excess: float) -> None:
        """One stall of ``excess`` [s], found by the tick at ``t_detected`` (the stall lies just before it)."""
        self._hist.append((t_detected, self.total))
        self.total += excess

    def since(self, t: float) -> float:
        """Stall time [s] detected after ``t`` (only the last ``keep`` stalls are remembered: older ones count
        for nothing, which can only make an input look older, never fresher)."""
        for t_det, before in self._hist:
            if t_det > t:
                return self.total - before
        return 0.0


class Freshness:
    """Age [s] of an input slot: ``now - t_rx`` minus the own stall time detected since ``t_rx``.

    age = (now - t_rx) - sum of own stalls detected in (t_rx, now]
    """

    __slots__ = ("slot", "stalls")

    def __init__(self, slot: Slot, stalls: OwnStalls) -> None:
        self.slot = slot
        self.stalls = stalls

    def age(self, now: float) -> float:
        t_rx = self.slot.t_rx
        return now - t_rx - self.stalls.since(t_rx)


class Transit:
    """Lateness [s] of each message of one stream beyond the quickest transit seen.

    late_k = (t_rx,k - stamp_k) - d_min,   d_min = min over k of (t_rx,k - stamp_k), let creep up at DRIFT

    The sender's clock need not be the receiver's (``stamp`` is the sender's: its host's monotonic clock): only
    differences count. A sender restarted on the same host stamps on the same clock, so the least transit holds
    across its restart; a stamp that goes backwards is a sender on a new clock (a rebooted host, or another one):
    the least transit starts over.
    """

    __slots__ = ("d_min", "_t_min", "_stamp")

    def __init__(self) -> None:
        self.d_min = float("inf")
        self._t_min = 0.0
        self._stamp = float("-inf")

    def late(self, t_rx: float, stamp: float) -> float:
        if stamp < self._stamp:
            self.d_min = float("inf")  # a new clock
        self._stamp = stamp
        d = t_rx - stamp
        bound = self.d_min + DRIFT * (t_rx - self._t_min)
        if d <= bound:
            self.d_min, self._t_min = d, t_rx
            return 0.0
        return d - bound
