"""A ``bus.mcap`` read back and checked (:mod:`deploy.bag.schema` for the layout).

:func:`open_bag` refuses, with one line saying why (:class:`BagError`): a missing file, a file that is not
MCAP, an MCAP file that is not a remanip bus recording (no ``remanip`` profile or metadata), a truncated or
damaged one (its summary or a chunk cannot be read: a recorder killed before it closed the file), one of another
layout (``bag_version``) or wire schema version (``schema_version``, ``common.messages.SCHEMA_VERSION``).
"""

from __future__ import annotations

import json
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.errors import RemanipError
from common.messages import SCHEMA_VERSION
from deploy.bag import schema

MAGIC = b"\x89MCAP0\r\n"


class BagError(RemanipError, ValueError):
    """A bus recording that cannot be used, and why."""


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded message: its place in the recording (``i``), receive time ``t`` [s] on the recorder's clock,
    ``topic`` after ``remanip/<robot>/``, the header's ``sender``, the wire ``data``; ``event``: the virtual
    clock's event it was sent in (-1: not known, a distributed recording)."""

    i: int
    t: float
    topic: str
    sender: str
    data: bytes
    event: int = -1


@dataclass
class Bag:
    """A checked recording: its metadata, the scenario it was made with, and its messages in order."""

    path: Path
    meta: dict[str, str]
    end: dict[str, str]
    records: list[Record] = field(default_factory=list)

    @property
    def clock(self) -> str:
        return self.meta.get("clock", "")

    @property
    def exact(self) -> bool:
        """Whether the receive times are the recording clock's own (a virtual clock: a bit-identical replay)."""
        return self.clock == "virtual"

    @property
    def scenario(self) -> dict[str, Any]:
        return json.loads(self.meta["scenario"])

    @property
    def delayed(self) -> frozenset[str]:
        """Topics an emulated link delayed in the run (``simulate --link-*``): recorded when delivered."""
        return frozenset(json.loads(self.meta.get("delayed", "[]")))

    @property
    def run_end(self) -> tuple[int, float] | None:
        """(messages before the run loop ended, time then [s]), where the recorder knew it (``simulate``)."""
        if "run_end_seq" not in self.end:
            return None
        return int(self.end["run_end_seq"]), float(self.end["run_end_t"])

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.records:
            out[r.topic] = out.get(r.topic, 0) + 1
        return out


def locate(path: str | Path) -> Path:
    """``path`` itself if it is a file, else ``path/bus.mcap``; raises BagError when there is none."""
    p = Path(path)
    f = p / schema.FILE if p.is_dir() else p
    if not f.is_file():
        raise BagError(f"{path}: no {schema.FILE} (written by `remanip simulate|run --record DIR` unless --no-bus)"
                       if p.is_dir() else f"{path}: no such file")
    return f


def open_bag(path: str | Path, messages: bool = True) -> Bag:
    """Read and check the recording at ``path`` (a file, or a run directory holding bus.mcap); raises BagError."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    f = locate(path)
    with open(f, "rb") as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise BagError(f"{f}: not an MCAP file (no MCAP magic at its start)")
        fh.seek(0)
        try:
            reader = make_reader(fh)
            header = reader.get_header()
            meta: dict[str, str] = {}
            end: dict[str, str] = {}
            for m in reader.iter_metadata():
                if m.name == schema.META:
                    meta = dict(m.metadata)
                elif m.name == schema.META_END:
                    end = dict(m.metadata)
        except (McapError, EOFError, ValueError, KeyError, OSError) as e:
            raise BagError(f"{f}: truncated or damaged MCAP file (was the recorder killed?): "
                           f"{type(e).__name__}: {e}") from None
        if header.profile != schema.PROFILE or not meta:
            raise BagError(f"{f}: an MCAP file, but not a remanip bus recording (profile {header.profile!r}, "
                           f"no {schema.META!r} metadata)")
        if meta.get("bag_version") != str(schema.BAG_VERSION):
            raise BagError(f"{f}: bus recording layout version {meta.get('bag_version')!r}; this remanip reads "
                           f"version {schema.BAG_VERSION}")
        if meta.get("schema_version") != str(SCHEMA_VERSION):
            raise BagError(f"{f}: recorded with wire schema version {meta.get('schema_version')!r}; this remanip "
                           f"speaks version {SCHEMA_VERSION} (replay it with the remanip that made it)")
        bag = Bag(f, meta, end)
        if messages:
            try:
                bag.records = _records(reader, meta.get("robot", "xr4000"))
            except (McapError, EOFError, ValueError, KeyError, OSError) as e:
                raise BagError(f"{f}: truncated or damaged MCAP file (a chunk cannot be read): "
                               f"{type(e).__name__}: {e}") from None
    return bag


def _records(reader, robot: str) -> list[Record]:
    exact = events = None
    for a in reader.iter_attachments():
        if a.name == schema.RX_TIME:
            exact = array("d")
            exact.frombytes(a.data)
        elif a.name == schema.RX_EVENT:
            events = array("q")
            events.frombytes(a.data)
    cut = len(f"remanip/{robot}/")
    raw = []
    for _schema, ch, msg in reader.iter_messages(log_time_order=False):
        raw.append((msg.sequence, msg.log_time, ch.topic, ch.metadata.get("sender", "?"), msg.data))
    raw.sort(key=lambda r: r[0])
    out = []
    for i, (seq, ns, topic, sender, data) in enumerate(raw):
        t = exact[seq] if exact is not None and seq < len(exact) else ns / 1e9
        ev = events[seq] if events is not None and seq < len(events) else -1
        out.append(Record(i, t, topic[cut:], sender, data, ev))
    return out


def info_lines(path: Path) -> list[str]:
    """What ``remanip replay DIR --info`` prints: the run's metadata, then per channel its topic, sender and
    message count (from the file's summary statistics, as ``mcap info`` shows them)."""
    from mcap.reader import make_reader

    bag = open_bag(path, messages=False)
    with open(bag.path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        raise BagError(f"{bag.path}: no summary statistics (truncated?)")
    st = summary.statistics
    span = (st.message_end_time - st.message_start_time) / 1e9
    out = [f"{bag.path}: {st.message_count} messages over {span:.3f} s, {bag.path.stat().st_size / 1e6:.1f} MB; "
           f"mode {bag.meta.get('mode')}, clock {bag.clock}, scenario {bag.scenario.get('name')}, "
           f"wire schema v{bag.meta.get('schema_version')}"]
    for cid, ch in sorted(summary.channels.items(), key=lambda kv: kv[1].topic):
        n = st.channel_message_counts.get(cid, 0)
        sch = summary.schemas.get(ch.schema_id)
        out.append(f"  {ch.topic:40s} {ch.metadata.get('sender', '?'):10s} {n:8d}  "
                   f"{sch.name if sch else '(no schema)'}")
    if bag.end.get("missed"):
        missed = json.loads(bag.end["missed"])
        out.append("recorder's loss (seq numbers never received): "
                   + (", ".join(f"{t} {n}" for t, n in sorted(missed.items())) or "none"))
    return out
