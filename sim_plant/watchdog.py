"""Torque watchdog of the plant: brakes when accepted torque commands stop (docs/safety.md; docs/design.md,
"Safety behaviour").

The plant is the robot: its drives judge commands in plant time, whatever the host's scheduler did. Silence is
counted on *every* plant tick, the back-to-back catch-up ticks after a plant stall included, and only an
accepted torque (``PlantWorld.command_torque``: one answering a joint state at most K ticks old) or a brake
request ends it. Brakes are due when the silence reaches ``timeout_s``. The ticks that started ``tolerance_s`` or
more late are counted apart, for the statistics only:

- raw silence: plant ticks since the latest command, whatever their lateness (the trip rule);
- on-time silence: the on-time ones among them (what a sender can be blamed for: the receiver's own stall is not).
"""

from __future__ import annotations

import math
from bisect import bisect_right

from common.errors import ParamError
from common.stats import EDGES, Histogram


class TorqueWatchdog:
    """Counts torque silence in ticks of ``dt`` [s]; :meth:`tick` says when the brakes are due."""

    def __init__(self, timeout_s: float, tolerance_s: float, dt: float) -> None:
        if not (dt > 0 and timeout_s > 0 and tolerance_s > 0):
            raise ParamError(f"TorqueWatchdog: need dt, timeout_s, tolerance_s > 0, "
                             f"got {dt}, {timeout_s}, {tolerance_s}")
        self.dt = dt
        self.tolerance_s = tolerance_s
        self.timeout_ticks = max(1, math.ceil(timeout_s / dt - 1e-9))  #: silent ticks (any lateness) that trip
        self.silence_raw = 0  #: [ticks] since the latest command
        self.silence_ontime = 0  #: [ticks] on-time ticks since the latest command
        self.late_ticks = 0  #: ticks whose lateness was >= tolerance_s (since start)
        self.fed = False  #: a command has arrived at least once
        self.gap_raw = Histogram()  #: [s] completed silences (command to command), raw; call flush() first
        self.gap_ontime = Histogram()  #: [s] completed silences, on-time ticks only; call flush() first
        self.max_raw = 0  #: [ticks] longest completed raw silence
        self.max_ontime = 0  #: [ticks] longest completed on-time silence
        self._unit_gaps = 0  #: completed one-tick silences not yet in the histograms

    def feed(self) -> None:
        """A torque command arrived: close the current silence and start a new one."""
        raw, ontime = self.silence_raw, self.silence_ontime
        if self.fed:
            if raw == 1 and ontime == 1:
                self._unit_gaps += 1  # the normal case: one per tick, recorded in bulk by flush()
            else:
                self.gap_raw.add(raw * self.dt)
                self.gap_ontime.add(ontime * self.dt)
                if raw > self.max_raw:
                    self.max_raw = raw
                if ontime > self.max_ontime:
                    self.max_ontime = ontime
        self.fed = True
        self.silence_raw = 0
        self.silence_ontime = 0

    def flush(self) -> None:
        """Record the pending one-tick gaps in the gap histograms (before reading them)."""
        k, self._unit_gaps = self._unit_gaps, 0
        if k:
            for h in (self.gap_raw, self.gap_ontime):
                h.counts[bisect_right(EDGES, self.dt)] += k
                h.n += k
                h.total += k * self.dt
                h.max = max(h.max, self.dt)
            self.max_raw = max(self.max_raw, 1)
            self.max_ontime = max(self.max_ontime, 1)

    def tick(self, lateness: float) -> bool:
        """Count one plant tick that started ``lateness`` [s] after its nominal time; True: brakes are due (silence
        of timeout_ticks plant ticks, late ones included)."""
        self.silence_raw += 1
        if lateness < self.tolerance_s:
            self.silence_ontime += 1
        else:
            self.late_ticks += 1
        return self.silence_raw >= self.timeout_ticks

    def counters(self) -> dict[str, int]:
        """Health counters: silences [ms] (current and longest completed) and late ticks."""
        self.flush()
        ms = 1000.0 * self.dt
        return {
            "torque_silence_raw_ms": round(self.silence_raw * ms),
            "torque_silence_ontime_ms": round(self.silence_ontime * ms),
            "torque_silence_raw_max_ms": round(self.max_raw * ms),
            "torque_silence_ontime_max_ms": round(self.max_ontime * ms),
            "late_ticks": self.late_ticks,
        }
