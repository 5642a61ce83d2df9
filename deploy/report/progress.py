"""Does the path advance? The ``progress`` check of the soak and of the fault matrix.

A system can keep every process alive, every message flowing and every histogram healthy while doing nothing
useful: seen, the reference lay in joint 1's blocked sector and the arm's IK refused it at 65 Hz for good, with the
base at rest in its dead zone. This tracker watches what the robot is for: the path parameter s (from
``arm/gripper_ref``) and the true gripper error ||r_dg - r_g|| (r_g from ``plant/truth``).

Fed samples ``add(t, s, e_true, faulted)`` (t [s], any rate of about 1 Hz or faster), it keeps:

- the unwrapped progress s_u = laps + s, a lap counted each time s wraps from near 1 to near 0 (``repeat`` paths);
- the longest *stall*: the longest interval over which s_u advanced by less than ``ds_min`` [m of path, over the
  path's arc length] while nothing was faulted. A faulted sample (the caller knows: a fault injected, a process
  down, the reference stale) restarts the interval, so a fault's own hold is not blamed; a completed path
  (s = 1, not repeating) is not a stall either;
- the longest interval with the true gripper error above ``e_max`` [m], faulted samples again excluded.

Verdict: passed when the longest stall <= ``stall_max_s`` and the longest error spell <= ``e_max_s``;
*not checked* (None) when fewer than two samples arrived, when the samples cover less than ``stall_max_s`` (a run
too short to tell a stall from a wait), or when more than half of the span was faulted (a reference or ground
truth the observer does not get cannot show progress either way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

STALL_MAX_S = 30.0  #: [s] the longest the path may stand still while nothing is faulted
DS_MIN_M = 0.02  #: [m] of path: less advance than this counts as standing still
E_MAX_M = 0.10  #: [m] true gripper error bound
E_MAX_S = 30.0  #: [s] the longest the true gripper error may stay above E_MAX_M
RULE = (f"s advances >= {100 * DS_MIN_M:g} cm of path in every {STALL_MAX_S:g} s while nothing is faulted, and the "
        f"true gripper error is above {1e3 * E_MAX_M:g} mm for at most {E_MAX_S:g} s at a time")


@dataclass
class Progress:
    """Progress of the path parameter and the true gripper error (module docstring)."""

    arc_length: float  #: [m] the path's length (s in [0, 1] spans it)
    repeat: bool = False
    stall_max_s: float = STALL_MAX_S
    ds_min_m: float = DS_MIN_M
    e_max_m: float = E_MAX_M
    e_max_s: float = E_MAX_S
    laps: int = 0
    n: int = 0
    t_first: float | None = None
    t_last: float | None = None
    s_last: float | None = None
    longest_stall_s: float = 0.0
    stall_at: float | None = None  #: [s] start of the longest stall
    longest_error_s: float = 0.0
    e_peak: float = 0.0  #: [m] largest true gripper error seen (faulted samples included)
    faulted_s: float = 0.0  #: [s] time covered by faulted samples (from each to the next)
    lap_times: list[float] = field(default_factory=list)  #: [s] when each lap completed
    _t_adv: float | None = None  #: [s] start of the current stall interval
    _su_adv: float = 0.0  #: s_u at its start
    _t_err: float | None = None  #: [s] start of the current error spell
    _faulted_last: bool = False

    @property
    def s_unwrapped(self) -> float:
        """laps + s [-]."""
        return self.laps + (self.s_last or 0.0)

    def add(self, t: float, s: float, e_true: float | None = None, faulted: bool = False) -> None:
        """One sample: time t [s], path parameter s [-], true gripper error [m] (None: unknown), faulted."""
        if not (math.isfinite(t) and math.isfinite(s)):
            return
        self.n += 1
        if self.t_last is not None and self._faulted_last:
            self.faulted_s += max(0.0, t - self.t_last)
        self._faulted_last = faulted
        self.t_first = t if self.t_first is None else self.t_first
        if self.s_last is not None and self.repeat and s < self.s_last - 0.5:
            self.laps += 1
            self.lap_times.append(t)
        self.s_last, self.t_last = s, t
        su = self.s_unwrapped
        done = s >= 1.0 and not self.repeat
        if faulted or done or self._t_adv is None or (su - self._su_adv) * self.arc_length >= self.ds_min_m:
            self._t_adv, self._su_adv = t, su
        elif t - self._t_adv > self.longest_stall_s:
            self.longest_stall_s, self.stall_at = t - self._t_adv, self._t_adv
        if e_true is not None and math.isfinite(e_true):
            self.e_peak = max(self.e_peak, e_true)
            if faulted or e_true <= self.e_max_m:
                self._t_err = None
            else:
                self._t_err = t if self._t_err is None else self._t_err
                self.longest_error_s = max(self.longest_error_s, t - self._t_err)

    def verdict(self) -> tuple[bool | None, str]:
        """(passed, detail); passed None: not checked (too few samples or too short a span)."""
        span = (self.t_last - self.t_first) if self.t_first is not None and self.t_last is not None else 0.0
        if self.n < 2 or span < self.stall_max_s:
            return None, f"not checked: {self.n} samples over {span:.0f} s (need >= {self.stall_max_s:g} s)"
        if self.faulted_s > 0.5 * span:
            return None, (f"not checked: faulted (reference or ground truth stale at the observer, or a fault) for "
                          f"{self.faulted_s:.0f} of {span:.0f} s")
        bad = []
        if self.longest_stall_s > self.stall_max_s:
            bad.append(f"s stood still {self.longest_stall_s:.0f} s from t = {self.stall_at:.0f} s")
        if self.longest_error_s > self.e_max_s:
            bad.append(f"true gripper error above {1e3 * self.e_max_m:g} mm for {self.longest_error_s:.0f} s")
        laps = f"{self.laps} laps, " if self.repeat else ""
        what = (f"{laps}s_u {self.s_unwrapped:.3f}, longest stall {self.longest_stall_s:.0f} s, longest error spell "
                f"{self.longest_error_s:.0f} s, peak error {1e3 * self.e_peak:.0f} mm")
        return not bad, "; ".join(bad + [what])

    def summary(self) -> dict:
        """The figures, JSON-able."""
        passed, detail = self.verdict()
        return {"passed": passed, "detail": detail, "laps": self.laps, "lap_times": self.lap_times,
                "s_unwrapped": self.s_unwrapped, "longest_stall_s": self.longest_stall_s, "stall_at": self.stall_at,
                "longest_error_s": self.longest_error_s, "e_peak_m": self.e_peak, "samples": self.n,
                "faulted_s": self.faulted_s}
