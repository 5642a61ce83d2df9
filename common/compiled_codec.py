"""The fast path of the message codec: one generated function per message type (docs/performance.md).

``common.messages`` defines the wire schema (each type's ``SPEC``) and its reference validator, a plan of
one checker per field that builds a dict of keyword arguments. That plan is the *definition*; this module
compiles, once per type, two straight-line functions with the same behaviour and no per-field calls:

- :func:`compile_encoder`: the msgpack-ready map in one dict display (same keys, same order, same values as
  ``to_wire``, so the bytes are identical);
- :func:`compile_decoder`: one validation pass over the decoded map that builds the message directly.
  It only *accepts*: on anything it does not accept at once (a missing key, a wrong type, a sum of a
  vector that is not finite...) it calls the reference validator, which gives the verdict, the reason
  and the detail (and takes the default of a missing ``OPTIONAL`` field: an older sender's message). So every
  refusal is the reference's own, and an input the fast path accepts is one the reference accepts with the same
  fields (checked by ``tests/common/test_compiled_codec.py``).

The vector test is a type loop (up to 16 elements) or ``NUMBERS.issuperset(map(type, val))`` (longer ones, one
C-level pass): every element a float or an int, never a bool; then ``isfinite(sum(val))`` (NaN and inf
propagate through a sum; a sum that overflows sends the vector to the reference, which looks at the elements
one by one).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

NUMBERS = frozenset((float, int))  #: element types of a number vector (bool is its own type: refused)


def compile_encoder(cls: type, header: tuple[tuple[str, str], ...], spec: dict[str, Any], version: int,
                    float_kind: str) -> Callable[[Any], dict]:
    """``to_wire`` of ``cls`` as one dict display: ``v``, the ``header`` fields, then the ``spec`` fields in order."""
    items = ['"v": _V', *(f'"{name}": m.{name}' for name, _kind in header)]
    for name, kind in spec.items():
        if isinstance(kind, tuple):
            items.append(f'"{name}": _vec(m.{name})')
        elif kind == float_kind:
            items.append(f'"{name}": _float(m.{name})')
        else:
            items.append(f'"{name}": m.{name}')
    src = f"def to_wire_{cls.__name__}(m):\n    return {{{', '.join(items)}}}\n"
    ns: dict[str, Any] = {"_V": version, "_vec": _vec, "_float": float}
    exec(compile(src, f"<encoder {cls.__name__}>", "exec"), ns)  # noqa: S102 - source built from SPEC only
    return ns[f"to_wire_{cls.__name__}"]


def _vec(val: Any) -> list:
    return val.tolist() if isinstance(val, np.ndarray) else [float(x) for x in val]  # as the reference to_wire


def compile_decoder(cls: type, header: tuple[tuple[str, str], ...], spec: dict[str, Any], version: int,
                    kinds: dict[str, str], max_str: int,
                    reference: Callable[[type, Any], Any]) -> Callable[[Any], Any] | None:
    """One accepting pass over a decoded map, building ``cls``; anything else goes to ``reference(cls, d)``.

    ``kinds`` names the scalar kinds: ``{"float": F, "uint": I, "bool": B, "str": S}``; a type with a
    field of any other scalar kind (Health's maps) gets no fast path (None).
    """
    fields = (*header, *spec.items())
    lines = [f"def from_wire_{cls.__name__}(d):",
             "    if type(d) is not dict:",
             "        return _ref(_cls, d)",
             "    v = d.get('v')",
             "    if type(v) is not int or v != _VERSION:",
             "        return _ref(_cls, d)",
             "    try:"]
    lines += [f"        x{i} = d[{name!r}]" for i, (name, _k) in enumerate(fields)]
    lines += ["    except KeyError:", "        return _ref(_cls, d)"]
    args = []
    for i, (name, kind) in enumerate(fields):
        x = f"x{i}"
        if isinstance(kind, tuple):
            k, n = kind
            length = f"len({x}) != {n}" if k == "v" else f"len({x}) > {n}"
            if k == "v" and n <= 16:  # short: an inline type loop is cheaper than a set test
                lines += [f"    if type({x}) is not list or {length}:", "        return _ref(_cls, d)",
                          f"    for e in {x}:", "        if type(e) is not float and type(e) is not int:",
                          "            return _ref(_cls, d)", f"    if not _isfinite(sum({x})):"]
            else:
                lines.append(f"    if type({x}) is not list or {length} or not _NUMBERS.issuperset(map(type, {x}))"
                             f" or not _isfinite(sum({x})):")
            args.append(f"{name}=_array({x}, _F64)")
        elif kind == kinds["float"]:
            lines.append(f"    if (type({x}) is not float and type({x}) is not int) or not _isfinite({x}):")
            args.append(f"{name}=float({x})")
        elif kind == kinds["uint"]:
            lines.append(f"    if type({x}) is not int or {x} < 0:")
            args.append(f"{name}={x}")
        elif kind == kinds["bool"]:
            lines.append(f"    if type({x}) is not bool:")
            args.append(f"{name}={x}")
        elif kind == kinds["str"]:
            lines.append(f"    if type({x}) is not str or len({x}) > {max_str}:")
            args.append(f"{name}={x}")
        else:
            return None
        lines.append("        return _ref(_cls, d)")
    order = [f.name for f in dataclasses.fields(cls)]  # positional: a third of the keyword call's cost
    by_name = dict(arg.split("=", 1) for arg in args)
    if set(order) != set(by_name):
        return None  # a field outside the header and SPEC (none today): keep to the reference
    lines.append(f"    return _cls({', '.join(by_name[f] for f in order)})")
    ns: dict[str, Any] = {"_cls": cls, "_ref": reference, "_VERSION": version,
                          "_NUMBERS": NUMBERS, "_isfinite": math.isfinite, "_array": np.array,
                          "_F64": np.dtype(np.float64)}
    exec(compile("\n".join(lines) + "\n", f"<decoder {cls.__name__}>", "exec"), ns)  # noqa: S102 - from SPEC only
    return ns[f"from_wire_{cls.__name__}"]
