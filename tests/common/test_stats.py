"""Loop statistics: histogram quantiles agree with numpy's within one bin; TaskStats counts
overruns and publishes a Health-valid map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import Health, decode, encode
from common.stats import EDGES, NBINS, Histogram, TaskStats

BIN = 10 ** 0.1  #: ratio of consecutive bin edges


def hist(xs) -> Histogram:
    h = Histogram()
    for x in xs:
        h.add(float(x))
    return h


def _within_one_bin(h: Histogram, xs: np.ndarray, p: float) -> None:
    true = float(np.percentile(xs, 100 * p, method="inverted_cdf"))  # the order statistic the histogram bins
    got = h.quantile(p)
    assert true <= got * (1 + 1e-12), (p, true, got)
    assert got <= true * BIN * (1 + 1e-12), (p, true, got)


@settings(max_examples=80, deadline=None)
@given(xs=st.lists(st.floats(1e-6, 9.9), min_size=1, max_size=400),
       p=st.sampled_from([0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0]))
def test_quantiles_are_numpy_percentiles_within_one_bin(xs, p):
    _within_one_bin(hist(xs), np.array(xs), p)


def test_quantiles_of_a_lognormal_loop_timing_sample():
    rng = np.random.default_rng(0)
    xs = np.exp(rng.normal(math.log(2e-4), 1.0, 20000))  # lateness-like: 200 us typical, long tail
    h = hist(xs)
    for p in (0.5, 0.9, 0.99, 0.999):
        _within_one_bin(h, xs, p)
    s = h.summary()
    assert s["n"] == len(xs)
    assert s["max"] == xs.max()
    assert s["mean"] == pytest.approx(xs.mean(), rel=1e-9)


def test_out_of_range_values_and_the_empty_histogram():
    assert Histogram().quantile(0.5) == 0.0
    assert Histogram().summary()["mean"] == 0.0
    big = hist([20.0, 30.0, 50.0])  # above the last edge: the quantile is the exact maximum
    assert big.quantile(0.5) == 50.0 and big.counts[-1] == 3
    neg = hist([-1e-3, -2e-3])  # negative values count in the first bin
    assert neg.counts[0] == 2 and neg.quantile(0.5) == EDGES[0]
    assert len(EDGES) + 1 == NBINS and EDGES[-1] == pytest.approx(10.0)


def test_merge_adds_bin_counts_and_keeps_quantiles_within_one_bin():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(1e-5, 1e-2, 500), rng.uniform(1e-4, 1e-1, 700)
    h = hist(a)
    h.merge(hist(b).counts)
    both = np.concatenate([a, b])
    assert h.counts == hist(both).counts and h.n == len(both)
    for p in (0.1, 0.5, 0.9, 0.99):
        _within_one_bin(h, both, p)
    assert h.max >= both.max()  # an upper bound once the other's values are only known by bin
    low = hist(b)
    low.merge(hist(a).counts)  # merging smaller values keeps the exact max
    assert low.max == b.max()
    with pytest.raises(ValueError):
        h.merge([1, 2, 3])


def test_task_stats_count_overruns_and_ticks():
    s = TaskStats("pid", period=0.001)
    s.record(0.0002, 0.0003)
    s.record(0.0015, 0.0001)  # started more than a period late
    s.record(0.0, 0.002)  # ran longer than a period
    s.tick()  # virtual-clock tick: counted, not timed
    assert s.overruns == 2
    d = s.to_dict()
    assert d["n"] == 4 and d["period"] == 0.001 and d["overruns"] == 2 and d["skipped"] == 0
    assert d["late_max"] == 0.0015 and d["exec_max"] == 0.002
    assert len(d["late_hist"]) == NBINS and sum(d["late_hist"]) == 3


def test_task_stats_map_is_a_valid_health_payload():
    s = TaskStats("pid", period=0.001)
    for k in range(100):
        s.record(k * 1e-5, 2e-4)
    msg = Health(node="arm", tasks={"pid": s.to_dict()}, counters={"drops": 0})
    back = decode(Health, encode(msg))
    assert back.tasks["pid"]["late_hist"] == s.to_dict()["late_hist"]


def test_share_from_counts_the_bins_wholly_at_or_above_a_duration():
    h = Histogram()
    assert h.share_from(1e-3) is None  # nothing recorded: nothing to share
    for x in [3e-4] * 6 + [9e-4] + [1.2e-3] * 2 + [2e-3]:
        h.add(x)
    assert h.share_from(EDGES[30]) == pytest.approx(0.3)  # exact at an edge (1 ms): 1.2 ms twice and 2 ms
    assert h.share_from(8e-4) == pytest.approx(0.3)  # 0.9 ms's bin [0.79, 1) ms is not wholly above: a lower bound
    assert h.share_from(EDGES[29]) == pytest.approx(0.4)
    assert h.share_from(0.0) == pytest.approx(1.0) and h.share_from(20.0) == 0.0
