"""Fuzz of every decoder (common.messages: each type of TOPICS, and Health).

Claims: on any input the decoder raises nothing but MessageError; a valid message round-trips byte
for byte; unknown extra keys do not make a valid message invalid; each targeted mutation of a valid
encoding is refused with the reason that names it; and the bus's receive path turns every refused
input into a counted drop. The generators (deploy/bench/fuzz_inputs.py) are the ones the benchmark
runs >= 100k times (``python -m deploy.bench.bench_fuzz``); here a few thousand examples in all.

The seeded generators draw from ``random.Random(seed)`` with the seed chosen by hypothesis: a failure
is reproducible from the reported (type, seed) but shrinks only the seed. The hypothesis-native
strategies below (bytes, msgpack structures, near-valid maps) shrink properly.
"""

from __future__ import annotations

import logging
import math
import random

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.bus import STREAM_DROPS, InMemoryBus
from common.clock import VirtualClock
from common.errors import MessageError
from common.messages import SCHEMA_VERSION, TOPICS, F, Health, decode, encode, message_type, to_wire
from deploy.bench.fuzz_inputs import ANY, GENERATORS, HEADER, REFUSED, TYPES, check, valid_message

FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
types = st.sampled_from(TYPES)
seeds = st.integers(0, 2**64 - 1)

#: the reasons a targeted mutation may be refused with (None: any reason)
REASONS: dict[str, set[str] | None] = {
    "delete": {"field", "version"}, "type_swap": {"type", "length", "nonfinite", "format"},
    "nonfinite": {"nonfinite", "type"}, "version": {"version"}, "huge": {"size", "length", "format", "type"},
    "header": {"type", "nonfinite"}, "truncate": {"format"},
}


def test_every_decoder_is_fuzzed():
    assert set(TYPES) == {*TOPICS.values(), Health}
    assert message_type("arm/health") is Health


@pytest.mark.parametrize("gen", sorted(GENERATORS))
@FAST
@given(cls=types, seed=seeds)
def test_generated_input_only_raises_message_error(gen, cls, seed):
    data, expect = GENERATORS[gen](random.Random(seed), cls)
    reason = check(cls, data, expect)  # raises anything but MessageError, and Unexpected on a wrong verdict
    allowed = REASONS.get(gen)
    if expect == REFUSED and allowed is not None:
        assert reason in allowed, f"{gen} refused with {reason!r}, expected one of {allowed}"


@settings(max_examples=200, deadline=None)
@given(cls=types, seed=seeds)
def test_valid_message_round_trips_byte_for_byte(cls, seed):
    msg = valid_message(random.Random(seed), cls)
    data = encode(msg)
    got = decode(cls, data)
    assert type(got) is cls
    assert encode(got) == data
    for name, kind in {**HEADER, **cls.SPEC}.items():
        val = getattr(got, name)
        if isinstance(kind, tuple):
            assert isinstance(val, np.ndarray) and val.dtype == float and np.array_equal(val, getattr(msg, name))
        elif kind == F:
            assert type(val) is float and math.isfinite(val)


@settings(max_examples=300, deadline=None)
@given(cls=types, data=st.binary(max_size=512))
def test_random_bytes_only_raise_message_error(cls, data):
    check(cls, data, ANY)


LEAVES = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=80)
          | st.binary(max_size=8))
VALUES = st.recursive(LEAVES, lambda c: st.lists(c, max_size=6) | st.dictionaries(st.text(max_size=8), c, max_size=6),
                      max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(cls=types, obj=VALUES)
def test_random_msgpack_structures_only_raise_message_error(cls, obj):
    check(cls, msgpack.packb(obj, use_bin_type=True), ANY)


@st.composite
def near_valid(draw, cls):
    """A map with the right version and every key, each value either valid for its kind or any value."""
    good = to_wire(valid_message(random.Random(draw(seeds)), cls))
    return {k: draw(st.just(v) | LEAVES | VALUES) if k != "v" else SCHEMA_VERSION for k, v in good.items()}


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_near_valid_maps_only_raise_message_error(data):
    cls = data.draw(types)
    check(cls, msgpack.packb(data.draw(near_valid(cls)), use_bin_type=True), ANY)


@pytest.mark.parametrize("topic", [*TOPICS, "base/health"])
def test_bus_counts_every_refused_input_as_a_drop(topic, caplog):
    """Through the receive path every transport uses: never raises; each input is delivered or a counted drop,
    with one warning per (topic, reason) in the rate-limit interval that names both."""
    cls, rng = message_type(topic), random.Random(topic)
    hub = InMemoryBus(VirtualClock())
    rx = hub.view("rx")
    slot = rx.latest(topic)
    names = sorted(GENERATORS)
    n_refused = 0
    caplog.set_level(logging.WARNING, logger="remanip.bus")
    for i in range(200):
        data, _ = GENERATORS[names[i % len(names)]](rng, cls)
        try:
            decode(cls, data)
        except MessageError:
            n_refused += 1
        rx._receive_bytes(topic, data)
    drops = {r: n for (t, r), n in rx.drops.items() if t == topic}
    assert slot.count + sum(drops.values()) == 200
    bad = sum(n for r, n in drops.items() if r not in STREAM_DROPS)
    assert bad == n_refused > 0
    warned = [r.getMessage() for r in caplog.records if r.name == "remanip.bus"]
    assert len(warned) == len(drops)  # the virtual clock stands still: once per (topic, reason)
    for reason in drops:
        assert any(topic in w and f"({reason})" in w for w in warned), (reason, warned)
    assert slot.value is None or all(np.isfinite(v).all() for v in to_wire(slot.value).values()
                                     if isinstance(v, (float, list)))
