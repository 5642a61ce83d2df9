"""What the fault tool puts on the bus: bad payloads, out-of-range values, forged and replayed messages.

Everything here builds bytes for a key ``remanip/<robot>/<topic>``; a raw zenoh session publishes them
(``deploy.faults.probe``). Nothing is sent through :class:`~common.bus.Publisher`, so nothing is stamped
or numbered for us: a forged message says exactly what the caller wants (:func:`forged`: its seq, stamp,
sender, incarnation ``inc`` or fields).

Bad payloads (:data:`BAD_KINDS`), each with the drop reason the receiving bus must count
(``common.messages.decode``; ``None``: any reason, the payload is random):

=============  ===========  ==============================================================
kind           reason       payload
=============  ===========  ==============================================================
``malformed``  format       bytes that are not msgpack
``truncated``  format       a valid encoding cut in half
``oversized``  size         one byte more than ``MAX_PAYLOAD``
``random``     (any)        a random msgpack structure (seeded)
``version``    version      a valid message with schema version ``SCHEMA_VERSION + 98``
``nonfinite``  nonfinite    a valid message with NaN (or inf) in a number field
``type``       type         a valid message with a string where a field wants a number / vector
``missing``    field        a valid message without one of its fields
=============  ===========  ==============================================================

Out-of-range values (:data:`OUT_OF_RANGE`): valid messages, finite numbers, physically absurd; the
decoder cannot know, the node must clamp or refuse them and count it.
"""

from __future__ import annotations

import math
import random
from typing import Any

import msgpack
import numpy as np

from common.messages import (
    HEADER,
    MAX_PAYLOAD,
    SCHEMA_VERSION,
    CmdVel,
    GripperRef,
    Health,
    JointState,
    JointTorque,
    Message,
    Odom,
    PoseEst,
    Scan,
    Truth,
    message_type,
    to_wire,
)

SENDER = "fault"  #: sender name of injected messages (a sender of its own: the real streams' seq is not touched)

BAD_KINDS: dict[str, str | None] = {"malformed": "format", "truncated": "format", "oversized": "size",
                                    "random": None, "version": "version", "nonfinite": "nonfinite",
                                    "type": "type", "missing": "field"}

#: topic -> (fields replaced in a valid message, who must count it: (node, counter))
OUT_OF_RANGE: dict[str, tuple[dict[str, Any], tuple[str, str]]] = {
    "arm/joint_torque": ({"tau": [1e6, -1e6, 1e6, -1e6, 1e6, -1e6]}, ("plant", "tau_clipped")),
    "base/cmd_vel": ({"vx": 50.0, "vy": 0.0, "omega": 40.0}, ("plant", "cmd_limited")),
    "plant/scan": ({"angle_step": 0.0}, ("base", "scan_angles")),
    "plant/joint_state": ({"q": [100.0, -100.0, 100.0, -100.0, 100.0, -100.0]}, ("arm", "pid_saturated")),
}

#: a message that answers another (the topic it answers): sent right after the newest of those, naming it
ANSWERS = {"arm/joint_torque": "plant/joint_state"}


def template(cls: type[Message]) -> Message:
    """A valid message of ``cls`` (zeros, a scan without returns), header filled as from :data:`SENDER`."""
    z3, z6 = np.zeros(3), np.zeros(6)
    msg: Message
    if cls is JointState:
        msg = JointState(z6, z6.copy())
    elif cls is JointTorque:
        msg = JointTorque(z6)
    elif cls is Odom:
        msg = Odom(0.0, 0.0, 0.0)
    elif cls is Scan:
        msg = Scan(-math.pi, 2 * math.pi / 720, np.full(720, 8.0))
    elif cls is GripperRef:
        msg = GripperRef(z3, 0.0, 0.0, z3.copy(), z3.copy())
    elif cls is CmdVel:
        msg = CmdVel(0.0, 0.0)
    elif cls is PoseEst:
        msg = PoseEst(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    elif cls is Truth:
        msg = Truth(0.0, z3, np.zeros(2), z3.copy(), z6, 1.0)
    elif cls is Health:
        msg = Health(SENDER)
    else:  # pragma: no cover - every topic type is above
        raise TypeError(f"no template for {cls.__name__}")
    msg.seq, msg.stamp, msg.sender = 1, 0.0, SENDER  # type: ignore[attr-defined]
    return msg


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _first(cls: type[Message], kinds: tuple[str, ...]) -> str | None:
    for name, kind in cls.SPEC.items():
        k = kind[0] if isinstance(kind, tuple) else kind
        if k in kinds:
            return name
    return None


def bad_payload(topic: str, kind: str, rng: random.Random, base: Message | None = None) -> bytes:
    """One payload of ``kind`` (:data:`BAD_KINDS`) for ``topic``, built from ``base`` (or a template)."""
    cls = message_type(topic)
    wire = to_wire(base if base is not None else template(cls))
    if kind == "malformed":
        return b"\xc1" + bytes(rng.randrange(256) for _ in range(rng.randint(0, 32)))  # 0xc1: never used
    if kind == "truncated":
        data = _pack(wire)
        return data[: len(data) // 2]
    if kind == "oversized":
        return _pack({**wire, "pad": "x" * MAX_PAYLOAD})[: MAX_PAYLOAD + 1]
    if kind == "random":
        return _pack(_structure(rng))
    if kind == "version":
        return _pack({**wire, "v": SCHEMA_VERSION + 98})
    if kind == "nonfinite":
        name = _first(cls, ("f", "v", "vv"))
        if name is None:  # Health: a counter
            return _pack({**wire, "counters": {"bad": rng.choice((math.nan, math.inf, -math.inf))}})
        val = rng.choice((math.nan, math.inf, -math.inf))
        return _pack({**wire, name: [val] * len(wire[name]) if isinstance(wire[name], list) else val})
    if kind == "type":
        name = _first(cls, ("f", "v", "vv", "s", "m"))
        return _pack({**wire, name: 12345 if cls.SPEC[name] == "s" else "not a number"})
    if kind == "missing":
        name = next(iter(cls.SPEC))
        return _pack({k: v for k, v in wire.items() if k != name})
    raise ValueError(f"unknown bad payload kind {kind!r}; one of {', '.join(BAD_KINDS)}")


def _structure(rng: random.Random, depth: int = 0) -> Any:
    r = rng.random()
    if depth > 2 or r < 0.3:
        return rng.choice((None, True, rng.randint(-1 << 40, 1 << 40), rng.random(), "v", "seq", b"\x00\x01",
                           math.nan, ""))
    if r < 0.6:
        return [_structure(rng, depth + 1) for _ in range(rng.randint(0, 6))]
    keys = ("v", *(name for name, _kind in HEADER), "q", "x", "ranges", "tau", "counters", "zz")
    return {rng.choice(keys): _structure(rng, depth + 1) for _ in range(rng.randint(0, 6))}


def forged(base: Message, seq: int | None = None, stamp: float | None = None, sender: str | None = None,
           fields: dict[str, Any] | None = None, inc: int | None = None) -> bytes:
    """``base`` re-encoded with its header (seq, stamp, sender, incarnation) and ``fields`` replaced (valid unless
    ``fields`` makes it not)."""
    wire = to_wire(base)
    if seq is not None:
        wire["seq"] = int(seq)
    if inc is not None:
        wire["inc"] = int(inc)
    if stamp is not None:
        wire["stamp"] = float(stamp)
    if sender is not None:
        wire["sender"] = sender
    wire.update(fields or {})
    return _pack(wire)


def out_of_range(topic: str, base: Message | None = None, seq: int = 1, answers: int | None = None) -> bytes:
    """A valid message on ``topic`` with the absurd values of :data:`OUT_OF_RANGE`, from :data:`SENDER`; a torque
    ``answers`` the joint state of that seq (:data:`ANSWERS`: the plant refuses a torque answering a state more than K
    ticks old before it looks at the values, docs/safety.md)."""
    if topic not in OUT_OF_RANGE:
        raise ValueError(f"no out-of-range values defined for {topic!r}; defined: {', '.join(OUT_OF_RANGE)}")
    cls = message_type(topic)
    fields = dict(OUT_OF_RANGE[topic][0])
    if answers is not None:
        if topic not in ANSWERS:
            raise ValueError(f"{topic!r} answers no message; those that do: {', '.join(ANSWERS)}")
        fields["js_seq"] = int(answers)
    return forged(base if base is not None else template(cls), seq=seq, sender=SENDER, fields=fields)
