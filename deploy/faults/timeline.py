"""The client side of the fault tool's probe (``deploy.faults.probe``): :class:`Probe` runs one as a child process
and fills a :class:`Timeline` with what it observes; :meth:`Probe.command` injects through it.

Records are the probe's JSON objects (``k`` the kind, ``t`` the arrival on ``time.monotonic()``, ``st`` the
sender's stamp, ``inc`` the sender's incarnation); :meth:`Timeline.event_time` turns a record into the moment it
was sent.
"""

from __future__ import annotations

import collections
import json
import math
import queue
import subprocess
import sys
import threading
from typing import Any


class Timeline:
    """Records of one probe by kind, appended as they arrive (thread-safe reads return copies)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by: dict[str, list[dict]] = collections.defaultdict(list)

    def add(self, rec: dict) -> None:
        with self._lock:
            self._by[rec["k"]].append(rec)

    def get(self, kind: str, since: float = -math.inf, until: float = math.inf, **match: Any) -> list[dict]:
        """Records of ``kind`` with ``since <= t <= until`` whose fields equal ``match``."""
        with self._lock:
            recs = self._by.get(kind, [])
            i = _bisect_t(recs, since)
            out = [r for r in recs[i:] if r["t"] <= until]
        return [r for r in out if all(r.get(k) == v for k, v in match.items())] if match else out

    def event_time(self, rec: dict, span: float = 30.0) -> float:
        """When ``rec`` was sent, on this probe's clock: its stamp plus the sender's clock offset, the least
        ``t - st`` among that sender's records of the same kind within ``span`` [s] and of the same process (its
        incarnation ``inc``: on one host a restarted sender stamps on the same clock, but its messages take their
        own way; and offsets within 1 s of each other: a forged stamp is not the sender's clock)."""
        d = rec["t"] - rec["st"]
        near = self.get(rec["k"], since=rec["t"] - span, until=rec["t"] + span, snd=rec["snd"], inc=rec.get("inc"))
        return rec["st"] + min((q["t"] - q["st"] for q in near if abs(q["t"] - q["st"] - d) < 1.0), default=d)

    def last(self, kind: str, **match: Any) -> dict | None:
        with self._lock:
            recs = list(self._by.get(kind, [])[-400:])
        for r in reversed(recs):
            if all(r.get(k) == v for k, v in match.items()):
                return r
        return None


def _bisect_t(recs: list[dict], t: float) -> int:
    lo, hi = 0, len(recs)
    while lo < hi:
        mid = (lo + hi) // 2
        if recs[mid]["t"] < t:
            lo = mid + 1
        else:
            hi = mid
    return lo


class Probe:
    """A probe child process: ``bus_args`` as for ``python -m deploy.faults.probe``, ``prefix`` e.g. ip netns exec."""

    def __init__(self, name: str, bus_args: list[str], prefix: list[str] = (), log=None, timeout: float = 30.0) -> None:
        self.name = name
        self.timeline = Timeline()
        self._replies: queue.Queue[dict] = queue.Queue()
        self._ids = iter(range(1, 1 << 30))
        self._lock = threading.Lock()
        self.proc = subprocess.Popen([*prefix, sys.executable, "-m", "deploy.faults.probe", *bus_args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log or None, text=True,
                                     bufsize=1, start_new_session=True)
        threading.Thread(target=self._read, daemon=True, name=f"probe-{name}").start()
        ready = self._reply(timeout)
        if ready.get("k") != "ready":
            self.close()
            raise RuntimeError(f"probe {name} did not start: {ready}")

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if rec.get("k") in ("ready", "done", "error"):
                self._replies.put(rec)
            else:
                self.timeline.add(rec)
        self._replies.put({"k": "error", "error": f"probe {self.name} exited ({self.proc.poll()})"})

    def _reply(self, timeout: float) -> dict:
        try:
            return self._replies.get(timeout=timeout)
        except queue.Empty:
            return {"k": "error", "error": f"no answer from probe {self.name} in {timeout:g} s"}

    def command(self, op: str, timeout: float = 30.0, **kw: Any) -> dict:
        """Run one injection command (see the module docstring); returns the reply, raises on an error."""
        with self._lock:
            cmd = {"id": next(self._ids), "op": op, **kw}
            self.proc.stdin.write(json.dumps(cmd) + "\n")  # type: ignore[union-attr]
            self.proc.stdin.flush()  # type: ignore[union-attr]
            reply = self._reply(timeout)
        if reply.get("k") != "done":
            raise RuntimeError(f"probe {self.name}: {op} {kw.get('topic', '')}: {reply.get('error')}")
        return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # type: ignore[union-attr]
                self.proc.wait(5.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
