"""How old the arm's inputs are, without blaming the sender for the receiver's own stalls, and judged in plant time
(docs/safety.md).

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
    """Age [s] of an input slot whose messages carry plant time ``t``: ``now - t_rx`` minus the own stall time
    detected since ``t_rx``, plus the content's lateness in plant time (``plant``; None: not judged).

    age = (now - t_rx) - sum of own stalls detected in (t_rx, now] + late(t_rx, t)
    """

    __slots__ = ("slot", "stalls", "plant")

    def __init__(self, slot: Slot, stalls: OwnStalls, plant: PlantTime | None = None) -> None:
        self.slot = slot
        self.stalls = stalls
        self.plant = plant

    def age(self, now: float) -> float:
        t_rx = self.slot.t_rx
        age = now - t_rx - self.stalls.since(t_rx)
        msg = self.slot.value
        if self.plant is not None and msg is not None:
            age += self.plant.lateness(t_rx, msg.t)  # type: ignore[attr-defined]
        return age
