"""The compiled codec (common/compiled_codec.py) against the reference validator of common/messages.py.

Claims: on every fuzz input (deploy/bench/fuzz_inputs.py) the compiled decoder gives the reference's verdict,
the same reason and detail when it refuses, and equal fields when it accepts; a valid message is accepted by
the fast path itself (the reference is not consulted); the compiled encoder's map is the reference's, key
for key and in order.
"""

from __future__ import annotations

import random

import msgpack
import numpy as np
import pytest

from common import messages
from common.errors import MessageError
from deploy.bench.fuzz_inputs import GENERATORS, TYPES, valid_message


def _reference_to_wire(msg: messages.Message) -> dict:
    d = {"v": messages.SCHEMA_VERSION, "seq": msg.seq, "stamp": msg.stamp, "sender": msg.sender, "inc": msg.inc}
    for name, kind in msg.SPEC.items():
        val = getattr(msg, name)
        if isinstance(kind, tuple):
            val = val.tolist() if isinstance(val, np.ndarray) else [float(x) for x in val]
        elif kind == messages.F:
            val = float(val)
        d[name] = val
    return d


def _verdict(fn, cls, d):
    try:
        return "ok", messages.to_wire(fn(cls, d))
    except MessageError as e:
        return "refused", (e.reason, e.detail)


@pytest.mark.parametrize("gen", sorted(GENERATORS))
@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_compiled_decoder_gives_the_reference_verdict(gen, cls):
    rng = random.Random(f"{gen}-{cls.__name__}")
    for _ in range(150):
        data, _expect = GENERATORS[gen](rng, cls)
        try:
            d = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
        except Exception:  # noqa: BLE001 - not a msgpack map: decode refuses it before any validation
            continue
        assert _verdict(messages.from_wire, cls, d) == _verdict(messages.validate, cls, d)


@pytest.mark.parametrize("cls", [c for c in TYPES if c is not messages.Health], ids=lambda c: c.__name__)
def test_valid_messages_take_the_fast_path(cls, monkeypatch):
    rng = random.Random(7)
    msgs = [valid_message(rng, cls) for _ in range(50)]
    wires = [messages.encode(m) for m in msgs]
    messages.decode(cls, wires[0])  # compiled now
    fast = messages._DECODERS[cls]
    assert fast is not None
    calls = []
    monkeypatch.setitem(fast.__globals__, "_ref", lambda c, d: calls.append(d) or messages.validate(c, d))
    for m, w in zip(msgs, wires, strict=True):
        assert messages.encode(messages.decode(cls, w)) == w
        assert messages.to_wire(m) == _reference_to_wire(m)
        assert list(messages.to_wire(m)) == list(_reference_to_wire(m))  # same key order: same bytes
    assert calls == []


def test_a_refused_message_goes_to_the_reference():
    js = messages.JointState(q=np.zeros(6), dq=np.zeros(6), seq=1, sender="plant")
    d = messages.to_wire(js)
    d["q"][3] = float("nan")
    with pytest.raises(MessageError) as e:
        messages.from_wire(messages.JointState, d)
    assert e.value.reason == "nonfinite"
    d = messages.to_wire(js)
    d["q"][0] = True
    with pytest.raises(MessageError) as e:
        messages.from_wire(messages.JointState, d)
    assert e.value.reason == "type"
