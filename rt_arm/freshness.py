"""How old the arm's inputs are, without blaming the sender for the receiver's own stalls, and judged in plant time
(docs/safety.md; docs/design.md, "Safety behaviour").

- :class:`OwnStalls`: this node's own stalls, each the lateness of one of its ticks beyond tolerance, kept with
  the time it was detected.
- :class:`Freshness`: the age of an input slot minus the own stall time detected after that input was received, plus
  how late its content arrived in plant time (``common.clock.PlantTime``). Crediting by *reception time* matters:
  a joint state received just before the process froze (SIGSTOP, a scheduler stall) is as old as the freeze when
  the first tick after it looks, and the freeze is the receiver's own; one received after the stall was detected gets
  no credit. Lateness in plant time matters as much: a state of the plant's catch-up burst after its own stall is
  stamped fresh and arrives now, but holds a state of up to the stall's length ago: it gets no credit either.
"""

from __future__ import annotations

import collections

from common.bus import Slot
from common.clock import PlantTime


class OwnStalls:
    """The receiver's own stalls [s]: ``total`` so far, and ``since(t)``, the part of them that lies after ``t``."""

    __slots__ = ("total", "_hist")

    def __init__(self, keep: int = 64) -> None:
        self.total = 0.0
        self._hist: collections.deque[tuple[float, float]] = collections.deque(maxlen=keep)  # (t detected, excess)

    def add(self, t_detected: float, excess: float) -> None:
        """One stall of ``excess`` [s], found by the tick at ``t_detected``: it lies in (t_detected - excess,
        t_detected]."""
        self._hist.append((t_detected, excess))
        self.total += excess

    def since(self, t: float) -> float:
        """Stall time [s] after ``t``: of each stall detected after ``t``, the part after ``t`` (all of it for a
        ``t`` before the stall; only the last ``keep`` stalls are remembered: older ones count for nothing, which can
        only make an input look older, never fresher)."""
        total = 0.0
        for t_det, excess in self._hist:
            if t_det > t:
                total += min(excess, t_det - t)
        return total


class Freshness:
    """Age [s] of an input slot whose messages carry plant time ``t``, net of the receiver's own stalls since.

        t_0 = t_rx - late(t_rx, t)        (when the content would have arrived by the quickest delivery seen)
        age = (now - t_0) - own stall time after t_0

    A content late in plant time (``plant``; None: not judged) is older by its lateness, unless the lateness is the
    receiver's own stall: the backlog of joint states found after the arm's own freeze was produced during the freeze,
    so its age is credited the part of the freeze after it; the plant's catch-up burst after *its* stall gets no
    credit, the receiver did not stall.
    """

    __slots__ = ("slot", "stalls", "plant")

    def __init__(self, slot: Slot, stalls: OwnStalls, plant: PlantTime | None = None) -> None:
        self.slot = slot
        self.stalls = stalls
        self.plant = plant

    def age(self, now: float) -> float:
        t0 = self.slot.t_rx
        msg = self.slot.value
        if self.plant is not None and msg is not None:
            t0 -= self.plant.lateness(t0, msg.t)  # type: ignore[attr-defined]
        return now - t0 - self.stalls.since(t0)
