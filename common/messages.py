"""Bus messages (docs/design.md, "Bus: key expressions and messages") and their msgpack codec.

On the wire every message is a msgpack map::

    {"v": SCHEMA_VERSION, "seq": int, "stamp": float [s], "sender": str, "inc": int, <fields>}

``inc`` is the sending process's incarnation (``common.bus.new_incarnation``): a restarted process has a newer
one, so a receiver tells a restart from a late copy without comparing stamps, which are the sender's host's
monotonic clock (``common.clock.WallClock``) and mean nothing on another host.

Vectors are msgpack arrays of numbers, never binary blobs, so any language can speak
it (docs/messages.md). :func:`decode` validates everything: version, presence and type
of every field, vector lengths, finite numbers, payload size. Anything wrong raises
:class:`~common.errors.MessageError` (and nothing else), which nodes count and drop.
Keys a receiver does not know are ignored (forward compatibility within a version). A field added to a type
after its first release is named in the type's ``OPTIONAL``: a receiver takes its default when an older sender
leaves it out (backward compatibility within a version); every other field is required.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
import numpy as np

from common.compiled_codec import compile_decoder, compile_encoder
from common.errors import MessageError

SCHEMA_VERSION = 2  #: 2: the header carries the sender's incarnation ``inc`` (1 had none)
#: [bytes] larger payloads are refused before parsing, and never sent (common.zenoh_bus). Zenoh 1.10's low-latency
#: transport (the mesh's) loses a payload of about 49,150 bytes or more, and with it every message of that link for
#: the next seconds, sometimes for good (measured: 49,140 bytes arrive, 49,152 do not; the default transport carries
#: both). The limit stays well below that, so a bad peer's oversized payload arrives to be refused by this rule
#: instead of breaking the link (docs/reliability.md, finding 12). The largest real message, a scan of MAX_SCAN
#: rays, is 37 KB.
MAX_PAYLOAD = 40960
MAX_STR = 64  #: [chars] longest sender / key string
MAX_SCAN = 4096  #: [-] most laser rays in one scan
MAX_MAP_ITEMS = 256  #: [-] most keys in one health map (per level)
MAX_LANDMARKS = 256  #: [-] most landmark indices in one PoseEst.matched

# field kinds
F = "f"  # finite float (ints accepted)
I = "i"  # non-negative int  # noqa: E741
B = "b"  # bool
S = "s"  # short str
M = "m"  # map of str -> number | str | bool | list of numbers | map (depth <= 3)


def V(n: int) -> tuple[str, int]:
    """A float vector of exactly ``n`` finite numbers."""
    return ("v", n)


def VV(n_max: int) -> tuple[str, int]:
    """A float vector of at most ``n_max`` finite numbers."""
    return ("vv", n_max)


@dataclass(slots=True)
class Message:
    """Base of every message; the header is filled by the publisher."""

    SPEC: ClassVar[dict[str, Any]] = {}
    #: SPEC fields added after the type's first release: absent on the wire -> the dataclass default
    OPTIONAL: ClassVar[frozenset[str]] = frozenset()

    def header(self) -> tuple[int, float, str, int]:
        return self.seq, self.stamp, self.sender, self.inc  # type: ignore[attr-defined]


@dataclass(slots=True)
class JointState(Message):
    """plant -> arm, 1 kHz: joint positions q [rad] and velocities dq [rad/s]; braked: brakes engaged; t [s]: the
    plant time of q and dq (optional; -1: not stated, an older sender's: judged by reception alone)."""

    q: np.ndarray
    dq: np.ndarray
    braked: bool = False
    t: float = -1.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"q": V(6), "dq": V(6), "braked": B, "t": F}
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"t"})  #: added with the plant-time safety rules


@dataclass(slots=True)
class JointTorque(Message):
    """arm -> plant, 1 kHz: joint torques tau [N m]; js_seq: the joint_state seq answered; brake: request brakes."""

    tau: np.ndarray
    js_seq: int = 0
    brake: bool = False
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"tau": V(6), "js_seq": I, "brake": B}


@dataclass(slots=True)
class Odom(Message):
    """plant -> arm, base, 5 Hz: base pose x, y [m], theta [rad] and velocity vx, vy [m/s], omega [rad/s] (world);
    t [s]: the plant time of the sample (optional; -1: not stated, judged by reception alone)."""

    x: float
    y: float
    theta: float
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    t: float = -1.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"x": F, "y": F, "theta": F, "vx": F, "vy": F, "omega": F, "t": F}
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"t"})  #: added with the plant-time safety rules


@dataclass(slots=True)
class Scan(Message):
    """plant -> base, 10 Hz: planar laser in the base frame; ranges [m], range_max means no return; t [s]: the plant
    time of the scan (optional; -1: not stated, judged by reception alone)."""

    angle_min: float
    angle_step: float
    ranges: np.ndarray
    range_max: float = 8.0
    t: float = -1.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"angle_min": F, "angle_step": F, "ranges": VV(MAX_SCAN), "range_max": F,
                                      "t": F}
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"t"})  #: added with the plant-time safety rules


@dataclass(slots=True)
class GripperRef(Message):
    """arm -> base, 65 Hz: reference r_dg [m] (world), progress s, factor C, arm's estimate r_g [m] and r_b [m];
    t_plant [s]: the stamp (plant clock) of the joint state the step used, so a receiver can pair the reference
    with ground truth of the same moment."""

    r_dg: np.ndarray
    s: float
    C: float
    r_g: np.ndarray
    r_b: np.ndarray
    done: bool = False
    t_plant: float = 0.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"r_dg": V(3), "s": F, "C": F, "r_g": V(3), "r_b": V(3), "done": B,
                                      "t_plant": F}


@dataclass(slots=True)
class CmdVel(Message):
    """base -> plant, 2 Hz: base velocity vx, vy [m/s], omega [rad/s] (world frame); t_odom [s]: the plant time of
    the odometry the command was computed from, which the plant judges the command's age by (optional; -1: not
    stated, an older sender's: judged by the command timeout alone)."""

    vx: float
    vy: float
    omega: float = 0.0
    t_odom: float = -1.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"vx": F, "vy": F, "omega": F, "t_odom": F}
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"t_odom"})  #: added with the plant-time safety rules


@dataclass(slots=True)
class PoseEst(Message):
    """base -> arm, at each odometry sample (5 Hz) with ``[localisation] landmarks``: the base pose x, y [m],
    theta [rad] (world) the laser localisation estimates at the instant of the odometry pose odom_x, odom_y
    [m], odom_theta [rad] it belongs to; std_x, std_y [m], std_theta [rad]: the filter's standard deviations;
    landmarks: landmark measurements fused since the previous estimate (0: the filter coasted on odometry);
    matched (optional): the landmarks those measurements were of, as indices into the scenario's obstacles
    (``[[obstacles]]`` in file order, 0-based), ascending, each once (empty: none)."""

    x: float
    y: float
    theta: float
    odom_x: float
    odom_y: float
    odom_theta: float
    std_x: float = 0.0
    std_y: float = 0.0
    std_theta: float = 0.0
    landmarks: int = 0
    matched: np.ndarray = field(default_factory=lambda: np.zeros(0))
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"x": F, "y": F, "theta": F, "odom_x": F, "odom_y": F, "odom_theta": F,
                                      "std_x": F, "std_y": F, "std_theta": F, "landmarks": I,
                                      "matched": VV(MAX_LANDMARKS)}
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"matched"})  #: a PoseEst without it still decodes


@dataclass(slots=True)
class Truth(Message):
    """plant -> telemetry, 65 Hz: ground truth. base = (x, y, theta) [m, rad]; v_b [m/s]; r_g [m] world;
    q [rad]; clearance [m] from the base centre to the nearest obstacle surface; contact; limit_hits (count);
    cmd_age [s]: plant time since the base command it applies arrived (-1: none yet)."""

    t: float
    base: np.ndarray
    v_b: np.ndarray
    r_g: np.ndarray
    q: np.ndarray
    clearance: float
    contact: bool = False
    limit_hits: int = 0
    braked: bool = False
    cmd_age: float = -1.0
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"t": F, "base": V(3), "v_b": V(2), "r_g": V(3), "q": V(6),
                                      "clearance": F, "contact": B, "limit_hits": I, "braked": B, "cmd_age": F}


@dataclass(slots=True)
class Health(Message):
    """node -> anyone, 1 Hz: tasks = {task: loop statistics}; counters = {name: int} (drops, stale inputs...)."""

    node: str
    tasks: dict = field(default_factory=dict)
    counters: dict = field(default_factory=dict)
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""
    inc: int = 0
    SPEC: ClassVar[dict[str, Any]] = {"node": S, "tasks": M, "counters": M}


#: topic (after ``remanip/<robot>/``) -> message type; ``<node>/health`` is Health
TOPICS: dict[str, type[Message]] = {
    "plant/joint_state": JointState,
    "arm/joint_torque": JointTorque,
    "plant/odom": Odom,
    "plant/scan": Scan,
    "arm/gripper_ref": GripperRef,
    "base/cmd_vel": CmdVel,
    "base/pose_est": PoseEst,
    "plant/truth": Truth,
}


def message_type(topic: str) -> type[Message]:
    """The message type carried on ``topic``; raises KeyError for an unknown topic."""
    if topic in TOPICS:
        return TOPICS[topic]
    if topic.endswith("/health") and topic.count("/") == 1:
        return Health
    raise KeyError(f"unknown topic {topic!r}; known: {sorted(TOPICS)} and <node>/health")


# ---------------------------------------------------------------- encoding

def to_wire(msg: Message) -> dict[str, Any]:
    """The msgpack-ready map of ``msg`` (header, then the SPEC fields in order; vectors as lists of floats)."""
    cls = type(msg)
    fn = _ENCODERS.get(cls)
    if fn is None:
        fn = _ENCODERS[cls] = compile_encoder(cls, HEADER, cls.SPEC, SCHEMA_VERSION, F)
    return fn(msg)


_ENCODERS: dict[type, Callable[[Message], dict[str, Any]]] = {}
_packers = threading.local()  #: one reused msgpack.Packer per thread (a Packer is not thread-safe)


def encode(msg: Message) -> bytes:
    """Serialise ``msg`` to msgpack bytes."""
    try:
        pack = _packers.pack
    except AttributeError:
        pack = _packers.pack = msgpack.Packer(use_bin_type=True).pack
    return pack(to_wire(msg))


# ---------------------------------------------------------------- decoding
#
# Each message type's SPEC is compiled once into a plan of (field, checker) pairs. A number
# is a float or an int (never a bool) and must be finite. A long list of numbers is checked
# in two passes that keep the Python work per element minimal: a type-only loop, then one
# ``sum``, which is finite only if every element is (NaN and inf propagate); only when
# the sum is not finite are the elements looked at one by one (a sum can also overflow).


def _finite_numbers(name: str, val: list) -> None:
    """Raise unless every element of ``val`` is a finite float or int (bool is refused)."""
    if len(val) <= 16:  # short: one fused loop is cheapest
        for x in val:
            t = type(x)
            if t is not float and t is not int:
                raise MessageError("type", f"{name}: expected numbers, got {t.__name__}")
            if not math.isfinite(x):
                raise MessageError("nonfinite", f"{name}: NaN or infinite value")
        return
    for x in val:
        t = type(x)
        if t is not float and t is not int:
            raise MessageError("type", f"{name}: expected numbers, got {t.__name__}")
    if not math.isfinite(sum(val)) and not all(map(math.isfinite, val)):
        raise MessageError("nonfinite", f"{name}: NaN or infinite value")


def _check_map(name: str, m: Any, depth: int) -> None:
    if type(m) is not dict:
        raise MessageError("type", f"{name}: expected a map")
    if len(m) > MAX_MAP_ITEMS:
        raise MessageError("length", f"{name}: more than {MAX_MAP_ITEMS} keys")
    for k, v in m.items():
        if type(k) is not str or len(k) > MAX_STR:
            raise MessageError("type", f"{name}: keys must be strings of <= {MAX_STR} chars")
        t = type(v)
        if t is dict:
            if depth >= 3:
                raise MessageError("length", f"{name}.{k}: maps nested deeper than 3")
            _check_map(f"{name}.{k}", v, depth + 1)
        elif t is list:
            if len(v) > MAX_MAP_ITEMS:
                raise MessageError("length", f"{name}.{k}: lists hold at most {MAX_MAP_ITEMS} numbers")
            _finite_numbers(f"{name}.{k}", v)
        elif t is str:
            if len(v) > MAX_STR:
                raise MessageError("length", f"{name}.{k}: string longer than {MAX_STR}")
        elif t is bool:
            pass
        elif t is float or t is int:
            if not math.isfinite(v):
                raise MessageError("nonfinite", f"{name}.{k}: not finite")
        else:
            raise MessageError("type", f"{name}.{k}: unsupported value type {t.__name__}")


def _float(name: str, val: Any) -> float:
    t = type(val)
    if t is not float and t is not int:
        raise MessageError("type", f"{name}: expected a number, got {t.__name__}")
    if not math.isfinite(val):
        raise MessageError("nonfinite", f"{name}: NaN or infinite value")
    return float(val)


def _uint(name: str, val: Any) -> int:
    if type(val) is not int or val < 0:
        raise MessageError("type", f"{name}: expected a non-negative integer")
    return val


def _bool(name: str, val: Any) -> bool:
    if type(val) is not bool:
        raise MessageError("type", f"{name}: expected a boolean")
    return val


def _str(name: str, val: Any) -> str:
    if type(val) is not str or len(val) > MAX_STR:
        raise MessageError("type", f"{name}: expected a string of <= {MAX_STR} chars")
    return val


def _map(name: str, val: Any) -> dict:
    _check_map(name, val, 1)
    return val


def _vector(n: int, exact: bool) -> Callable[[str, Any], np.ndarray]:
    def check(name: str, val: Any) -> np.ndarray:
        if type(val) is not list:
            raise MessageError("type", f"{name}: expected an array of numbers")
        if (len(val) != n) if exact else (len(val) > n):
            raise MessageError("length", f"{name}: expected {'exactly' if exact else 'at most'} {n} values, "
                                         f"got {len(val)}")
        _finite_numbers(name, val)
        return np.array(val, dtype=float)

    return check


_SCALARS: dict[str, Callable[[str, Any], Any]] = {F: _float, I: _uint, B: _bool, S: _str, M: _map}
#: the header fields after ``v``, each with its kind (one place: the codec, its compiled fast path, the fuzzer)
HEADER = (("seq", I), ("stamp", F), ("sender", S), ("inc", I))
_PLANS: dict[type, tuple[tuple[str, Callable[[str, Any], Any], str], ...]] = {}


def _plan(cls: type[Message]) -> tuple[tuple[str, Callable[[str, Any], Any], str], ...]:
    """The compiled checks of ``cls``: (field, checker, message if missing), header first."""
    plan = []
    for name, kind in (*HEADER, *cls.SPEC.items()):
        if isinstance(kind, tuple):
            k, n = kind
            if k not in ("v", "vv"):
                raise AssertionError(f"unknown vector kind {kind!r}")  # pragma: no cover - programming error
            check = _vector(n, exact=k == "v")
        elif kind in _SCALARS:
            check = _SCALARS[kind]
        else:
            raise AssertionError(f"unknown field kind {kind!r}")  # pragma: no cover - programming error
        where = "header field" if any(name == h for h, _k in HEADER) else "field"
        plan.append((name, check, f"{cls.__name__}: missing {where} {name!r}"))
    _PLANS[cls] = tuple(plan)
    return _PLANS[cls]


def from_wire(cls: type[Message], d: Any) -> Message:
    """Validate a decoded map ``d`` as a ``cls`` message; raises MessageError.

    The compiled fast path (``common.compiled_codec``) accepts what this plan accepts and hands everything
    else to :func:`validate`, the reference, for the verdict and the reason."""
    fn = _compiled(cls)
    return validate(cls, d) if fn is None else fn(d)


def _compiled(cls: type[Message]) -> Callable[[Any], Message] | None:
    """The compiled decoder of ``cls`` (made on first use), None for a type the compiler leaves to the reference."""
    fn = _DECODERS.get(cls, _UNCOMPILED)
    if fn is _UNCOMPILED:
        fn = _DECODERS[cls] = compile_decoder(cls, HEADER, cls.SPEC, SCHEMA_VERSION,
                                              {"float": F, "uint": I, "bool": B, "str": S}, MAX_STR, validate)
    return fn  # type: ignore[return-value]


_DECODERS: dict[type, Callable[[Any], Message] | None] = {}
_UNCOMPILED = object()


def validate(cls: type[Message], d: Any) -> Message:
    """The reference validator: check a decoded map ``d`` field by field as a ``cls`` message; raises
    MessageError (the definition of what the wire accepts, docs/messages.md)."""
    if type(d) is not dict:
        raise MessageError("format", "payload is not a msgpack map")
    v = d.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise MessageError("version", f"schema version {v!r}, expected {SCHEMA_VERSION}")
    plan = _PLANS.get(cls) or _plan(cls)
    kw: dict[str, Any] = {}
    for name, check, missing in plan:
        if name not in d:
            if name in cls.OPTIONAL:
                continue  # an older sender's message: the field's default
            raise MessageError("field", missing)
        kw[name] = check(name, d[name])
    return cls(**kw)


def decode(cls: type[Message], data: bytes | bytearray | memoryview) -> Message:
    """Parse and validate msgpack ``data`` as a ``cls`` message; raises only MessageError."""
    dec = _BYTE_DECODERS.get(cls)
    if dec is None:
        dec = _BYTE_DECODERS[cls] = decoder(cls)
    return dec(data)


_BYTE_DECODERS: dict[type, Callable[[bytes | bytearray | memoryview], Message]] = {}


def decoder(cls: type[Message]) -> Callable[[bytes | bytearray | memoryview], Message]:
    """``decode(cls, data)`` as one function of ``data`` (a receiver binds it once per topic): the size limit,
    msgpack's parse, then the compiled validation pass of ``cls`` (the reference where there is none)."""
    fast = _compiled(cls)
    check: Callable[[Any], Message] = fast if fast is not None else (lambda d: validate(cls, d))
    unpackb = msgpack.unpackb

    def decode_bytes(data: bytes | bytearray | memoryview) -> Message:
        if len(data) > MAX_PAYLOAD:
            raise MessageError("size", f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD}")
        try:
            d = unpackb(data, raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
        except Exception as e:  # msgpack raises many types (ExtraData, ValueError, TypeError...)
            raise MessageError("format", f"not valid msgpack: {type(e).__name__}") from None
        return check(d)

    return decode_bytes
