"""Fuzz inputs for the message decoders, shared by ``tests/common/test_fuzz.py`` and ``bench_fuzz``.

Every generator is a function ``gen(rng, cls) -> (data, expect)`` of a ``random.Random`` and a
message type: ``data`` is the wire payload to decode as ``cls`` and ``expect`` what the decoder must
do with it:

- ``VALID``: decode it, and re-encoding gives the same values (a valid message round-trips, and
  unknown extra keys are ignored, not refused);
- ``REFUSED``: raise :class:`~common.errors.MessageError` (the mutation broke a rule);
- ``ANY``: either, but nothing other than MessageError (random input that may, rarely, be valid).

Valid messages are random but within the documented limits (``common.messages``). Mutations of a
valid encoding: bit flips, truncation, deletion of a field, type swaps, NaN/inf injection, huge
lengths (in the value and in the msgpack length header), wrong schema version, bad headers, extra keys.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from common import messages
from common.messages import (
    MAX_MAP_ITEMS,
    MAX_PAYLOAD,
    MAX_SCAN,
    MAX_STR,
    TOPICS,
    B,
    F,
    Health,
    I,
    M,
    Message,
    S,
    encode,
    to_wire,
)

VALID, REFUSED, ANY = "valid", "refused", "any"
#: every decoder: the types carried on the topics, and Health
TYPES: tuple[type[Message], ...] = (*dict.fromkeys(TOPICS.values()), Health)
HEADER = dict(messages.HEADER)  #: header field -> kind
V = messages.SCHEMA_VERSION
EXTREME = (0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308)
NONFINITE = (math.nan, math.inf, -math.inf)
Gen = Callable[[random.Random, type[Message]], tuple[bytes, str]]


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


# ---------------------------------------------------------------- valid values

def _float(rng: random.Random) -> float:
    r = rng.random()
    if r < 0.1:
        return rng.choice(EXTREME)
    if r < 0.2:
        return float(rng.randint(-1000, 1000))
    return rng.uniform(-1e3, 1e3) * 10.0 ** rng.randint(-6, 6)


def _int(rng: random.Random) -> int:
    return rng.choice((0, 1, rng.randint(0, 1 << 16), rng.randint(0, (1 << 64) - 1)))


_ASCII = [chr(c) for c in range(32, 127)]
_UNICODE = [chr(c) for c in (*range(0, 0x250), *range(0x4E00, 0x4F00), *range(0xE000, 0xE010), *range(0x1F600, 0x1F650),
                              0x10FFFF, 0xFEFF, 0x200B)]  # control, Latin, CJK, private, emoji, edges; no surrogates


def _str(rng: random.Random, n_max: int = MAX_STR) -> str:
    n = rng.choice((0, 1, rng.randint(0, n_max), n_max))
    return "".join(rng.choices(_ASCII if rng.random() < 0.5 else _UNICODE, k=n))


def _map(rng: random.Random, depth: int = 1, n_max: int = 24) -> dict[str, Any]:
    """A health map: str -> number | str | bool | list of numbers | map, nested at most 3 deep."""
    out: dict[str, Any] = {}
    for _ in range(rng.choice((0, 1, rng.randint(0, n_max)))):
        kind = rng.choice("fisbl" + ("m" if depth < 3 else ""))
        out[_str(rng, 16)] = (_float(rng) if kind == "f" else _int(rng) if kind == "i" else _str(rng) if kind == "s"
                              else rng.random() < 0.5 if kind == "b"
                              else [_float(rng) for _ in range(rng.randint(0, 16))] if kind == "l"
                              else _map(rng, depth + 1, 6))
    return out


_SCALES = [10.0 ** k for k in range(-6, 7)]


def _vector(rng: random.Random, n: int) -> np.ndarray:
    """``n`` finite floats of random magnitudes, a few of them extreme."""
    if n <= 32:
        v = np.array([(2.0 * rng.random() - 1.0) * rng.choice(_SCALES) for _ in range(n)], dtype=float)
    else:
        g = np.random.default_rng(rng.getrandbits(64))
        v = g.uniform(-1.0, 1.0, n) * 10.0 ** g.integers(-6, 7, n)
    if n and rng.random() < 0.3:
        v[rng.randrange(n)] = rng.choice(EXTREME)
    return v


def _value(rng: random.Random, kind: Any) -> Any:
    if isinstance(kind, tuple):
        k, n = kind
        if k == "vv":
            n = min(rng.choice((0, 1, 361, rng.randint(0, 64), rng.randint(0, 64), rng.randint(0, n), n)), n)
        return _vector(rng, n)
    if kind == B:
        return rng.random() < 0.5
    return {F: _float, I: _int, S: _str, M: _map}[kind](rng)


def valid_message(rng: random.Random, cls: type[Message]) -> Message:
    """A random valid ``cls`` message whose encoding fits in MAX_PAYLOAD."""
    while True:
        kw = {name: _value(rng, kind) for name, kind in cls.SPEC.items()}
        msg = cls(**kw, seq=_int(rng), stamp=_float(rng), sender=_str(rng), inc=_int(rng))  # type: ignore[call-arg]
        if len(encode(msg)) <= MAX_PAYLOAD:
            return msg


# ---------------------------------------------------------------- invalid values per field kind

def _invalid(rng: random.Random, kind: Any) -> Any:
    """A value the decoder must refuse for a field of ``kind`` (a type swap or a broken limit)."""
    common: list[Any] = [None, b"", {}, "1.0"]
    if isinstance(kind, tuple):
        k, n = kind
        good = [_float(rng) for _ in range(n if k == "v" else 1)]
        bad_elem = rng.choice((None, "x", True, [1.0], {}, b""))
        return rng.choice(common + [1.0, [*good[:-1], bad_elem], [0.0] * (n + 1)] + ([good[:-1]] if k == "v" else []))
    if kind == F:
        return rng.choice(common + [True, False, [1.0]])
    if kind == I:
        return rng.choice(common + [-1, -(1 << 63), 1.0, True, [1]])
    if kind == B:
        return rng.choice(common + [0, 1, "true", [True]])
    if kind == S:
        return rng.choice([None, b"", {}, 1, ["a"], "x" * (MAX_STR + 1)])
    return rng.choice([[], 1.0, "m", None, {str(i): i for i in range(MAX_MAP_ITEMS + 1)},  # kind == M
                       {"a": {"b": {"c": {"d": 1}}}}, {"k": [1.0] * (MAX_MAP_ITEMS + 1)}, {"k": ["x"]},
                       {"k": "x" * (MAX_STR + 1)}, {"k": None}, {"k": b""}, {"x" * (MAX_STR + 1): 1},
                       {"k": [math.nan]}, {"k": math.inf}, {"k": {"j": -math.inf}}])


def _spec(cls: type[Message]) -> dict[str, Any]:
    return {**HEADER, **cls.SPEC}


def _wire(rng: random.Random, cls: type[Message]) -> dict[str, Any]:
    return to_wire(valid_message(rng, cls))


# ---------------------------------------------------------------- generators

def gen_valid(rng, cls):
    return encode(valid_message(rng, cls)), VALID


def gen_extra_keys(rng, cls):
    d = _wire(rng, cls)
    for _ in range(rng.randint(1, 4)):
        d.setdefault("x_" + _str(rng, 8), rng.choice((1, "new", [1.0, 2.0], {"a": None}, None, -1.5)))
    return _pack(d), VALID


def gen_delete(rng, cls):
    d = _wire(rng, cls)
    name = rng.choice(list(d))
    del d[name]
    return _pack(d), VALID if name in cls.OPTIONAL else REFUSED  # an older sender's message lacks an optional field


def gen_type_swap(rng, cls):
    d = _wire(rng, cls)
    name, kind = rng.choice(list(_spec(cls).items()))
    d[name] = _invalid(rng, kind)
    return _pack(d), REFUSED


def gen_nonfinite(rng, cls):
    d = _wire(rng, cls)
    floats = [n for n, k in _spec(cls).items() if k == F or (isinstance(k, tuple) and len(d[n]) > 0)]
    if not floats:  # Health: inject inside the maps
        d[rng.choice(("tasks", "counters"))] = rng.choice(({"k": math.nan}, {"k": {"j": [1.0, math.inf]}}))
        return _pack(d), REFUSED
    name = rng.choice(floats)
    if isinstance(d[name], list):
        d[name][rng.randrange(len(d[name]))] = rng.choice(NONFINITE)
    else:
        d[name] = rng.choice(NONFINITE)
    return _pack(d), REFUSED


def gen_version(rng, cls):
    d = _wire(rng, cls)
    # (a missing "v" is gen_delete's)
    d["v"] = rng.choice((0, V - 1, V + 1, -1, float(V), True, str(V), None, [V], 1 << 40))
    return _pack(d), REFUSED


def gen_huge(rng, cls):
    """Huge lengths: a value past the payload limit, or a msgpack header announcing far more than follows."""
    choice = rng.randrange(4)
    if choice == 0:  # a real oversize payload (a long vector or string)
        d = _wire(rng, cls)
        d[rng.choice(list(_spec(cls)))] = rng.choice(([1.0] * (MAX_PAYLOAD // 8), "x" * (MAX_PAYLOAD + 1)))
        return _pack(d), REFUSED
    if choice == 1:  # a longer-than-allowed scan that still fits in the payload
        d = _wire(rng, cls)
        vecs = [n for n, k in cls.SPEC.items() if isinstance(k, tuple)] or ["sender"]
        name = rng.choice(vecs)
        d[name] = [0.5] * (MAX_SCAN + 1) if name != "sender" else "s" * (MAX_STR + 1)
        return _pack(d), REFUSED
    head = rng.choice((b"\xdf", b"\xdd", b"\xdb", b"\xc6", b"\xc9"))  # map32 array32 str32 bin32 ext32
    body = _pack(_wire(rng, cls))
    cut = body[: rng.randrange(len(body) + 1)] if choice == 2 else body
    return head + struct.pack(">I", rng.choice((0xFFFFFFFF, 1 << 31, len(body) + 1))) + cut, REFUSED


def gen_header(rng, cls):
    d = _wire(rng, cls)
    name, kind = rng.choice(list(HEADER.items()))
    d[name] = rng.choice((_invalid(rng, kind), *([math.nan, math.inf] if kind == F else [])))
    return _pack(d), REFUSED


def gen_truncate(rng, cls):
    data = encode(valid_message(rng, cls))
    return data[: rng.randrange(len(data))], REFUSED  # a msgpack map cut short is never complete


def gen_bitflip(rng, cls):
    data = bytearray(encode(valid_message(rng, cls)))
    for _ in range(rng.choice((1, 1, 2, 8))):
        i = rng.randrange(len(data) * 8)
        data[i // 8] ^= 1 << (i % 8)
    return bytes(data), ANY


def gen_splice(rng, cls):
    """Bytes of a valid message of another type, or two encodings concatenated (msgpack ExtraData)."""
    other = encode(valid_message(rng, rng.choice(TYPES)))
    return (other + other if rng.random() < 0.3 else other), ANY


def gen_bytes(rng, cls):
    n = rng.choice((0, 1, rng.randint(0, 64), rng.randint(0, 4096), MAX_PAYLOAD + rng.randint(1, 64)))
    prefix = rng.choice((b"", b"\x80", bytes([0x80 | rng.randint(1, 15)]), b"\xde\xff\xff"))
    return prefix + rng.randbytes(n), ANY


def _structure(rng: random.Random, depth: int = 0) -> Any:
    """Any msgpack-able value: nil, bool, 64-bit ints, floats with NaN/inf, long str, bin, ext, array, map."""
    makers: list[Callable[[], Any]] = [
        lambda: None, lambda: rng.random() < 0.5, lambda: rng.choice((rng.randint(-(1 << 63), (1 << 64) - 1), -1)),
        lambda: rng.choice((_float(rng), *NONFINITE)), lambda: _str(rng, 80), lambda: rng.randbytes(rng.randint(0, 8)),
        lambda: rng.choice((msgpack.ExtType(rng.randint(0, 127), rng.randbytes(rng.randint(0, 4))),
                            msgpack.Timestamp(rng.randint(0, 1 << 33), rng.randint(0, 999_999_999)))),
        lambda: [_structure(rng, depth + 1) for _ in range(rng.randint(0, 8))],
        lambda: {rng.choice((_str(rng, 8), "v", *HEADER)): _structure(rng, depth + 1)
                 for _ in range(rng.randint(0, 8))},
    ]
    return makers[rng.randrange(len(makers) if depth < 4 else len(makers) - 2)]()


def gen_structure(rng, cls):
    """A random msgpack-able structure; half the time a map with a good version and header keys."""
    obj = _structure(rng)
    if rng.random() < 0.5:
        obj = {"v": V, **{k: _structure(rng, 2) for k in _spec(cls) if rng.random() < 0.8}}
    return _pack(obj), ANY


def gen_near(rng, cls):
    """Every field present, each value valid, invalid or random (the validator's every branch)."""
    d = _wire(rng, cls)
    for name, kind in _spec(cls).items():
        r = rng.random()
        d[name] = d[name] if r < 0.6 else _invalid(rng, kind) if r < 0.8 else _structure(rng, 2)
    return _pack(d), ANY


GENERATORS: dict[str, Gen] = {
    "valid": gen_valid, "extra_keys": gen_extra_keys, "delete": gen_delete, "type_swap": gen_type_swap,
    "nonfinite": gen_nonfinite, "version": gen_version, "huge": gen_huge, "header": gen_header,
    "truncate": gen_truncate, "bitflip": gen_bitflip, "splice": gen_splice, "bytes": gen_bytes,
    "structure": gen_structure, "near": gen_near,
}


# ---------------------------------------------------------------- the oracle

class Unexpected(AssertionError):
    """The decoder's answer broke the generator's expectation (refused a valid message, accepted a broken one)."""


def check(cls: type[Message], data: bytes, expect: str) -> str:
    """Decode ``data`` as ``cls`` and judge it: returns ``"ok"`` or the MessageError reason.

    Any exception other than MessageError propagates (that is the bug a fuzzer looks for). An accepted
    message must hold only finite numbers and re-encode to the values of the known keys of ``data``;
    :class:`Unexpected` is raised if ``expect`` says otherwise.
    """
    from common.errors import MessageError
    from common.messages import decode

    try:
        msg = decode(cls, data)
    except MessageError as e:
        if expect == VALID:
            raise Unexpected(f"{cls.__name__}: valid input refused ({e})") from None
        return e.reason
    if expect == REFUSED:
        raise Unexpected(f"{cls.__name__}: broken input accepted: {to_wire(msg)}")
    wire = to_wire(msg)
    for name, val in wire.items():
        if isinstance(val, float) and not math.isfinite(val) or isinstance(val, list) and not np.isfinite(val).all():
            raise Unexpected(f"{cls.__name__}.{name}: non-finite value accepted")
    raw = msgpack.unpackb(data, raw=False)
    for name in cls.OPTIONAL:  # an older sender's message: the receiver holds the default
        raw.setdefault(name, wire[name])
    for name, kind in _spec(cls).items():  # ints are accepted for floats (and may round)
        if kind == F:
            raw[name] = float(raw[name])
        elif isinstance(kind, tuple):
            raw[name] = [float(x) for x in raw[name]]
    if msgpack.unpackb(encode(msg)) != {k: v for k, v in raw.items() if k in wire}:
        raise Unexpected(f"{cls.__name__}: does not round-trip: {raw} -> {wire}")
    return "ok"
