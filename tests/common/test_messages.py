"""The wire codec of common.messages: round trips, each refusal with its reason, and robustness.

The cases are built from each type's SPEC, so a new message type or field is covered without
editing this file. Claims: every message survives encode -> decode unchanged; each kind of bad
input is refused with MessageError and the reason named in common.errors; no input, however
malformed, makes decode raise anything else.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.errors import MessageError
from common.messages import (
    MAX_MAP_ITEMS,
    MAX_PAYLOAD,
    MAX_STR,
    SCHEMA_VERSION,
    TOPICS,
    B,
    F,
    Health,
    I,
    M,
    Message,
    S,
    decode,
    encode,
    message_type,
    to_wire,
)

TYPES: list[type[Message]] = [*TOPICS.values(), Health]
HEADER = ("v", "seq", "stamp", "sender", "inc")


def _value(kind, k: int = 0):
    """A valid value of field ``kind``; ``k`` varies it."""
    if isinstance(kind, tuple):
        n = kind[1] if kind[0] == "v" else min(kind[1], 40)
        return np.linspace(-1.5, 2.5, n) + k
    return {F: 0.25 + k, I: 3 + k, B: bool(k % 2), S: f"n{k}",
            M: {"pid": {"n": 10 + k, "late": [1e-4, 2e-3], "ok": True, "who": "arm"}, "drops": k}}[kind]


def make(cls: type[Message], k: int = 0) -> Message:
    msg = cls(**{name: _value(kind, k) for name, kind in cls.SPEC.items()})
    msg.seq, msg.stamp, msg.sender, msg.inc = 7 + k, 1.5 + k, "plant", 1_700_000_000_000_000 + k  # type: ignore[attr-defined]
    return msg


def wire(cls: type[Message], **changes) -> dict:
    d = to_wire(make(cls))
    d.update(changes)
    return d


def refused(cls: type[Message], data: bytes | dict) -> str:
    """The reason ``decode`` refuses ``data`` (a map is packed first); fails if it is accepted."""
    raw = data if isinstance(data, bytes) else msgpack.packb(data, use_bin_type=True)
    with pytest.raises(MessageError) as e:
        decode(cls, raw)
    return e.value.reason


def fields_of(cls: type[Message], pred) -> list[tuple[type[Message], str, object]]:
    return [(cls, name, kind) for name, kind in cls.SPEC.items() if pred(kind)]


def all_fields(pred) -> list[tuple[type[Message], str, object]]:
    return [case for cls in TYPES for case in fields_of(cls, pred)]


def ident(case) -> str:
    return f"{case[0].__name__}.{case[1]}" if isinstance(case, tuple) else str(case)


def same(a: Message, b: Message) -> bool:
    for name in (*a.SPEC, "seq", "stamp", "sender", "inc"):
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            if not (isinstance(y, np.ndarray) and y.dtype == float and np.array_equal(x, y)):
                return False
        elif x != y or type(x) is not type(y):
            return False
    return True


# ---------------------------------------------------------------- round trips

@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_every_type_round_trips(cls):
    msg = make(cls, 3)
    back = decode(cls, encode(msg))
    assert type(back) is cls
    assert same(msg, back)
    assert encode(back) == encode(msg)


def test_every_topic_has_a_type_and_health_topics_map_to_health():
    for topic, cls in TOPICS.items():
        assert message_type(topic) is cls
    assert message_type("arm/health") is Health
    with pytest.raises(KeyError):
        message_type("arm/nothing")
    with pytest.raises(KeyError):
        message_type("a/b/health")


finite = st.floats(allow_nan=False, allow_infinity=False)


def _strategy(kind):
    if isinstance(kind, tuple):
        n = kind[1]
        size = {"min_size": n, "max_size": n} if kind[0] == "v" else {"max_size": min(n, 50)}
        return st.lists(finite, **size).map(lambda v: np.array(v, dtype=float))
    return {F: finite, I: st.integers(0, 2**64 - 1), B: st.booleans(), S: st.text(max_size=MAX_STR),
            M: st.dictionaries(st.text(max_size=8), st.one_of(finite, st.booleans(), st.text(max_size=8)),
                               max_size=5)}[kind]


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_valid_messages_round_trip(cls, data):
    msg = cls(**{name: data.draw(_strategy(kind), label=name) for name, kind in cls.SPEC.items()})
    msg.seq = data.draw(st.integers(0, 2**64 - 1))  # type: ignore[attr-defined]
    msg.stamp = data.draw(finite)  # type: ignore[attr-defined]
    msg.sender = data.draw(st.text(max_size=MAX_STR))  # type: ignore[attr-defined]
    msg.inc = data.draw(st.integers(0, 2**64 - 1))  # type: ignore[attr-defined]
    assert same(msg, decode(cls, encode(msg)))


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_unknown_keys_are_ignored(cls):
    assert same(make(cls), decode(cls, msgpack.packb(wire(cls, extra=[1, 2], zz="new"))))


def test_long_vector_whose_sum_overflows_is_still_finite_and_accepted():
    ranges = [1.7e308] * 100  # every value finite, their sum is not
    msg = decode(TOPICS["plant/scan"], msgpack.packb(wire(TOPICS["plant/scan"], ranges=ranges)))
    assert np.all(msg.ranges == 1.7e308)


# ---------------------------------------------------------------- refusals

@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("v", [SCHEMA_VERSION + 1, SCHEMA_VERSION - 1, 0, "1", 1.0, True, None])
def test_unknown_version_is_refused(cls, v):
    assert refused(cls, wire(cls, v=v)) == "version"


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_missing_version_is_refused(cls):
    d = wire(cls)
    del d["v"]
    assert refused(cls, d) == "version"


@pytest.mark.parametrize("case", [(c, n, None) for c in TYPES for n in (*c.SPEC, *HEADER[1:])
                                  if n not in c.OPTIONAL], ids=ident)
def test_missing_field_is_refused(case):
    cls, name, _ = case
    d = wire(cls)
    del d[name]
    assert refused(cls, d) == "field"


OPTIONAL_FIELDS = [(c, n, None) for c in TYPES for n in sorted(c.OPTIONAL)]


def test_some_type_has_an_optional_field():
    assert OPTIONAL_FIELDS, "the optional-field rule is tested on nothing"


@pytest.mark.parametrize("case", OPTIONAL_FIELDS, ids=ident)
def test_missing_optional_field_takes_its_default(case):
    """An older sender's message (without a field added later) still decodes, on the fast path's fallback too."""
    cls, name, _ = case
    assert name in cls.SPEC
    d = wire(cls)
    del d[name]
    got = decode(cls, msgpack.packb(d))
    default = getattr(cls(**{n: _value(k) for n, k in cls.SPEC.items() if n != name}), name)
    assert np.array_equal(getattr(got, name), default)
    for other in cls.SPEC:
        if other != name:
            assert np.array_equal(getattr(got, other), getattr(make(cls), other)), other
    d[name] = "not a value"  # present, it is checked like any field
    assert refused(cls, d) in ("type", "length")


BAD_TYPES = {
    F: ["1.0", True, None, [1.0], {"x": 1.0}],
    I: [-1, 1.0, True, "3", None],
    B: [1, 0, "true", None],
    S: [3, None, ["a"], "x" * (MAX_STR + 1)],
    M: [[1], "m", 3, None],
}


@pytest.mark.parametrize("case", all_fields(lambda k: not isinstance(k, tuple)), ids=ident)
def test_wrong_scalar_type_is_refused(case):
    cls, name, kind = case
    for bad in BAD_TYPES[kind]:
        assert refused(cls, wire(cls, **{name: bad})) == "type", (name, bad)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_wrong_header_type_is_refused(cls):
    for name, bad in [("seq", -1), ("seq", 1.5), ("stamp", "now"), ("sender", 42), ("sender", "s" * (MAX_STR + 1)),
                      ("inc", -1), ("inc", 2.5), ("inc", True), ("inc", "7")]:
        assert refused(cls, wire(cls, **{name: bad})) == "type", (name, bad)


VECTORS = all_fields(lambda k: isinstance(k, tuple))


@pytest.mark.parametrize("case", VECTORS, ids=ident)
def test_wrong_vector_type_is_refused(case):
    cls, name, kind = case
    good = list(_value(kind))
    for bad in [1.0, "abc", {"0": 1.0}, None, [*good[:-1], "1"], [*good[:-1], True], [*good[:-1], None],
                [*good[:-1], [1.0]]]:
        assert refused(cls, wire(cls, **{name: bad})) == "type", (name, bad)


@pytest.mark.parametrize("case", VECTORS, ids=ident)
def test_wrong_vector_length_is_refused(case):
    cls, name, (k, n) = case
    bads = [[0.0] * (n + 1)] + ([[0.0] * (n - 1), []] if k == "v" else [])
    for bad in bads:
        assert refused(cls, wire(cls, **{name: bad})) == "length", (name, len(bad))


@pytest.mark.parametrize("case", all_fields(lambda k: k == F or isinstance(k, tuple)), ids=ident)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_nonfinite_number_is_refused(case, bad):
    cls, name, kind = case
    if kind == F:
        value: object = bad
    else:  # the bad value last, so a check that stops early or sums the wrong way is caught
        value = [*list(_value(kind))[:-1], bad]
    assert refused(cls, wire(cls, **{name: value})) == "nonfinite"


def test_nonfinite_stamp_and_inf_minus_inf_are_refused():
    js = TOPICS["plant/joint_state"]
    assert refused(js, wire(js, stamp=math.nan)) == "nonfinite"
    scan = TOPICS["plant/scan"]
    assert refused(scan, wire(scan, ranges=[1.0] * 30 + [math.inf, -math.inf])) == "nonfinite"


def test_bad_health_maps_are_refused_with_their_reason():
    cases = {
        "nonfinite": [{"a": math.nan}, {"a": {"b": [1.0, math.inf]}}],
        "length": [{f"k{i}": 1 for i in range(MAX_MAP_ITEMS + 1)}, {"a": {"b": {"c": {"d": 1}}}},
                   {"a": [1.0] * (MAX_MAP_ITEMS + 1)}, {"a": "s" * (MAX_STR + 1)}],
        "type": [{"a": None}, {"a": [1.0, "x"]}, {"a": [True]}, {"k" * (MAX_STR + 1): 1}],
    }
    for reason, maps in cases.items():
        for m in maps:
            assert refused(Health, wire(Health, counters=m)) == reason, m
    ok = {"a": {"b": {"c": 1.0}}, "l": [1, 2.5], "s": "x", "t": True}  # depth 3 is the limit, not beyond
    assert decode(Health, msgpack.packb(wire(Health, tasks=ok))).tasks == ok


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_oversize_payload_is_refused_before_parsing(cls):
    data = encode(make(cls))
    assert refused(cls, data + b"\x00" * (MAX_PAYLOAD + 1 - len(data))) == "size"
    assert refused(cls, b"\xff" * (MAX_PAYLOAD + 1)) == "size"  # not even looked at


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_not_a_map_is_refused(cls):
    for obj in [[1, 2, 3], 1.0, "v", None, True, [to_wire(make(cls))]]:
        assert refused(cls, msgpack.packb(obj)) == "format", obj
    assert refused(cls, msgpack.packb({**to_wire(make(cls)), 1: 2})) == "format"  # map keys must be strings


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_truncated_or_garbage_bytes_are_refused(cls):
    data = encode(make(cls))
    for cut in (1, len(data) // 2, len(data) - 1):
        assert refused(cls, data[:cut]) == "format", cut
    assert refused(cls, b"") == "format"
    assert refused(cls, data + b"\x01") == "format"  # trailing data
    assert refused(cls, b"\xc1" * 8) == "format"  # a never-used msgpack byte


def test_binary_and_extension_values_are_refused():
    js = TOPICS["plant/joint_state"]
    for obj in [b"\x00" * 48, msgpack.ExtType(5, b"abc")]:
        assert refused(js, msgpack.packb(wire(js, q=obj), use_bin_type=True)) == "format"


# ---------------------------------------------------------------- robustness

def _decode_any(cls: type[Message], data: bytes) -> None:
    try:
        decode(cls, data)
    except MessageError as e:
        assert e.reason in {"version", "field", "type", "length", "nonfinite", "size", "format"}


@settings(max_examples=300, deadline=None)
@given(cls=st.sampled_from(TYPES), data=st.binary(max_size=400))
def test_random_bytes_only_raise_message_error(cls, data):
    _decode_any(cls, data)


scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(),
                    st.text(max_size=80), st.binary(max_size=8))
SPILL = ["v", "seq", "stamp", "sender", "q", "tau", "x", "ranges", "tasks", "r_dg", "base"]
objects = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=10), inner, max_size=8)), max_leaves=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cls=st.sampled_from(TYPES), obj=objects, spill=st.dictionaries(st.sampled_from(SPILL), objects, max_size=3))
def test_random_msgpack_objects_only_raise_message_error(cls, obj, spill):
    _decode_any(cls, msgpack.packb(obj, use_bin_type=True))
    near = to_wire(make(cls))
    near.update(spill)  # a valid message with some fields replaced by anything
    _decode_any(cls, msgpack.packb(near, use_bin_type=True))


def test_docs_messages_md_documents_every_field_of_every_type():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "messages.md").read_text()
    for topic in TOPICS:
        assert f"`{topic}`" in doc, topic
    for cls in TYPES:
        section = doc.split(f"### {cls.__name__}:", 1)
        assert len(section) == 2, f"no section for {cls.__name__}"
        body = section[1].split("\n### ", 1)[0]
        for name in cls.SPEC:
            assert f"| `{name}` |" in body, f"{cls.__name__}.{name} is not in docs/messages.md"
    for name in HEADER:
        assert f"| `{name}` |" in doc
