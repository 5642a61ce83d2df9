"""What ``bus.mcap`` holds, in one place (docs/messages.md, "The bus recording").

- One MCAP **channel** per (topic, sender): topic the full key expression ``remanip/<robot>/<topic>``, message
  encoding ``msgpack`` (the wire bytes, unchanged), channel metadata ``sender`` (the header's), ``robot`` and
  ``publish_time`` (which time the message's publish_time holds, below).
- One **schema** per message type, named ``remanip.<Type>``, encoding ``jsonschema``: generated from the type's
  SPEC and the header by :func:`json_schema` (the codec in ``common.messages`` stays the definition of what is
  accepted; the schema describes it for other tools).
- Each **message**: ``log_time`` the receive time on the recorder's clock [ns] (``remanip simulate``: the virtual
  clock; ``remanip run``: the recorder host's CLOCK_MONOTONIC, the clock every process of one host stamps with);
  ``publish_time`` the plant time it carries [ns] (:func:`plant_time`: the stamp of the plant's messages, the
  ``t_plant`` of a gripper reference), else the sender's own stamp; ``sequence`` the recorder's running count
  (0, 1, 2...: the order the recorder received them in).
- **Metadata** record ``remanip``: :data:`BAG_VERSION`, the wire ``schema_version``, robot, mode (simulate | run),
  the recorder's clock (virtual | monotonic), and the scenario as JSON (what replay builds the node from).
  Record ``remanip.end``: the messages received before the run loop ended (``run_end_seq``; the rest are the nodes'
  final safe commands), the time then, and per topic the messages received and the seq numbers missed.
- Attachment ``remanip/rx_time.f64`` (virtual-clock recordings only): the exact receive times as float64 [s],
  by sequence: nanoseconds lose the last bits of a virtual time, and a bit-identical replay needs them; and
  ``remanip/rx_event.i64``: the virtual clock's event (int64, ``VirtualClock.events``) each was sent in, which
  tells a replay which inputs came back inside a node's own publish (the arm's torque inside the plant's step).
"""

from __future__ import annotations

import json
from typing import Any

from common.messages import HEADER, SCHEMA_VERSION, TOPICS, B, F, Health, I, M, Message, S

BAG_VERSION = 1  #: this file layout; a reader refuses another
PROFILE = "remanip"  #: the MCAP header's profile
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
META = "remanip"  #: the metadata record of the run
META_END = "remanip.end"  #: the metadata record written when the recording closes
RX_TIME = "remanip/rx_time.f64"  #: the attachment of exact receive times (virtual clock)
RX_EVENT = "remanip/rx_event.i64"  #: the attachment of the virtual clock's event each message was sent in
FILE = "bus.mcap"  #: its name in a run directory

_KINDS: dict[str, dict[str, Any]] = {
    F: {"type": "number"},
    I: {"type": "integer", "minimum": 0},
    B: {"type": "boolean"},
    S: {"type": "string", "maxLength": 64},
    M: {"type": "object", "description": "str -> number | str | bool | list of numbers | map, depth <= 3"},
}


def schema_name(cls: type[Message]) -> str:
    return f"remanip.{cls.__name__}"


def _field(kind: Any) -> dict[str, Any]:
    if isinstance(kind, tuple):
        k, n = kind
        out: dict[str, Any] = {"type": "array", "items": {"type": "number"}, "maxItems": n}
        if k == "v":
            out["minItems"] = n
        return out
    return dict(_KINDS[kind])


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of the wire map of ``cls``: ``v`` (the schema version), the header, the
    SPEC fields; every field required but those of the type's OPTIONAL. Numbers are finite (not expressible in
    JSON schema; the codec refuses NaN and infinities)."""
    props: dict[str, Any] = {"v": {"const": SCHEMA_VERSION}}
    for name, kind in (*HEADER, *cls.SPEC.items()):
        props[name] = _field(kind)
    required = ["v", *(n for n, _k in HEADER), *(n for n in cls.SPEC if n not in cls.OPTIONAL)]
    doc = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": schema_name(cls),
            "description": doc, "type": "object", "properties": props, "required": required}


def schema_bytes(cls: type[Message]) -> bytes:
    return json.dumps(json_schema(cls), separators=(",", ":")).encode()


def message_types() -> list[type[Message]]:
    """Every message type with a schema: those of the data topics, then Health."""
    out: list[type[Message]] = []
    for cls in (*TOPICS.values(), Health):
        if cls not in out:
            out.append(cls)
    return out


def plant_time(topic: str, wire: dict[str, Any]) -> tuple[float | None, str]:
    """The plant time [s] a decoded wire map carries and where it came from: the stamp of a plant message (the
    plant's clock), the ``t_plant`` of a gripper reference; else the sender's stamp (``"stamp"``), or None for a
    map without one."""
    if topic.startswith("plant/"):
        return _num(wire.get("stamp")), "plant stamp"
    if "t_plant" in wire:
        return _num(wire.get("t_plant")), "t_plant"
    return _num(wire.get("stamp")), "sender stamp"


def _num(v: Any) -> float | None:
    return float(v) if type(v) in (int, float) else None
