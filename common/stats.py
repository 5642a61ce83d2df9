"""Fixed-memory timing histograms for loop statistics (docs/design.md, "Rates and loops").

Log-spaced bins from 1 us to 10 s, ten per decade. Recording is a ``bisect`` and an
increment: no allocation, so it is safe inside the 1 kHz loop.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right

#: bin upper edges [s]: 1e-6 * 10**(k/10), k = 0..70, so edges[-1] = 10 s; anything above is in the last bin
EDGES: tuple[float, ...] = tuple(1e-6 * 10 ** (k / 10) for k in range(71))
NBINS = len(EDGES) + 1


class Histogram:
    """Counts of durations [s] in log bins, plus exact count, sum and max."""

    __slots__ = ("counts", "n", "total", "max")

    def __init__(self) -> None:
        self.counts = [0] * NBINS
        self.n = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, x: float) -> None:
        """Record one duration ``x`` [s]; negative values count in the first bin."""
        self.counts[bisect_right(EDGES, x)] += 1
        self.n += 1
        self.total += x
        if x > self.max:
            self.max = x

    def share_from(self, x: float) -> float | None:
        """The share of the samples in the bins that lie wholly at or above ``x`` [s] (lower edge >= x): a lower
        bound of the share >= x, within one bin (a factor 10**0.1); None when empty."""
        if self.n == 0:
            return None
        return sum(self.counts[bisect_left(EDGES, x) + 1:]) / self.n

    def merge(self, counts: list[int]) -> None:
        """Add another histogram's bin counts (same bins).

        The other's exact total and max are not known: the total stays, and when the other
        has values in a bin above the one holding the current max, the max becomes that
        bin's upper edge (10 s for the last bin), so quantiles stay within one bin.
        """
        if len(counts) != NBINS:
            raise ValueError(f"merge needs {NBINS} bin counts, got {len(counts)}")
        top = -1
        for i, c in enumerate(counts):
            if c:
                self.counts[i] += c
                self.n += c
                top = i
        if top > bisect_right(EDGES, self.max):
            self.max = EDGES[min(top, len(EDGES) - 1)]

    def quantile(self, p: float) -> float:
        """Upper edge [s] of the bin holding the p-quantile (0 <= p <= 1); 0 when empty.

        The answer is within one bin (a factor 10**0.1 = 1.26) of the true quantile, and is
        clipped to the exact maximum when that is known.
        """
        if self.n == 0:
            return 0.0
        target = p * self.n
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= target and c:
                edge = EDGES[i] if i < len(EDGES) else float("inf")
                return min(edge, self.max) if self.max > 0 else edge
        return self.max

    def summary(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max / mean [s] and the count."""
        return {
            "n": self.n,
            "p50": self.quantile(0.5),
            "p99": self.quantile(0.99),
            "p999": self.quantile(0.999),
            "max": self.max,
            "mean": self.total / self.n if self.n else 0.0,
        }


class TaskStats:
    """Lateness (start minus deadline) and execution time of one task, and its overruns."""

    __slots__ = ("name", "period", "lateness", "exec", "overruns", "skipped")

    def __init__(self, name: str, period: float) -> None:
        self.name = name
        self.period = period
        self.lateness = Histogram()
        self.exec = Histogram()
        self.overruns = 0  #: ticks that started more than one period late or ran longer than a period
        self.skipped = 0  #: deadlines dropped because the task fell more than a period behind

    def record(self, lateness: float, exec_s: float) -> None:
        self.lateness.add(lateness)
        self.exec.add(exec_s)
        if lateness > self.period or exec_s > self.period:
            self.overruns += 1

    def tick(self) -> None:
        """Count one run without timing it (virtual clock: lateness and execution time are not measured)."""
        self.lateness.n += 1

    def to_dict(self) -> dict[str, object]:
        """What health publishes for this task: summaries and the raw lateness bins."""
        lat, ex = self.lateness.summary(), self.exec.summary()
        return {
            "period": self.period,
            "n": lat["n"],
            "late_p50": lat["p50"], "late_p99": lat["p99"], "late_p999": lat["p999"], "late_max": lat["max"],
            "exec_p50": ex["p50"], "exec_p99": ex["p99"], "exec_max": ex["max"],
            "overruns": self.overruns,
            "skipped": self.skipped,
            "late_hist": list(self.lateness.counts),
        }
