"""Two "hosts" on one machine: Linux network namespaces joined by a veth pair (docs/design.md, "Zenoh deployment").

:class:`TwoHosts` makes two namespaces, ``remanip-f<pid>-<n>-rt`` and ``remanip-f<pid>-<n>-linux``, each
with its loopback up, joined by one veth pair: ``10.42.0.1/30`` on the rt side and ``10.42.0.2/30`` on the
linux side (the addresses of ``deploy/run/zenoh/two_host/``; they exist only inside these namespaces, so
parallel runs never collide). A command runs on a host with ``ip netns exec`` (:meth:`TwoHosts.argv`),
which execs it in place: its pid is the one the caller sees, so signals reach it directly.

A partition is the veth link set down on both ends (:meth:`TwoHosts.link`); this kernel has neither
netem nor iptables, so delay, jitter, stalls and loss come from the userspace relay (``deploy.netsim.relay``)
run on the linux host in front of the inter-host link.

Clean-up: :meth:`TwoHosts.close` kills every process left in either namespace and deletes both (the
veth goes with them); it runs from ``__exit__`` and at interpreter exit. :func:`sweep_stale` removes
the namespaces of creators that died without closing (a killed test run).
"""

from __future__ import annotations

import atexit
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from common.errors import RemanipError

PREFIX = "remanip-f"
RT_ADDR, LINUX_ADDR, PREFIX_LEN = "10.42.0.1", "10.42.0.2", 30
_count = itertools.count()


class NetnsError(RemanipError, RuntimeError):
    """A namespace or link operation failed (the message carries ip's own words)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or f'exit {r.returncode}'}")
    return r


def unavailable() -> str | None:
    """Why network namespaces cannot be used here (None when they can): not Linux, not root, no ``ip``,
    or the kernel refuses a namespace or a veth pair (tried once, then removed)."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add, veth)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    try:
        with TwoHosts():
            pass
    except (NetnsError, OSError, subprocess.SubprocessError) as e:
        return f"cannot make namespaces joined by a veth pair here: {e}"
    return None


@dataclass(frozen=True)
class Host:
    """One namespace: its ``name`` (rt, linux), namespace ``ns``, veth ``dev`` and ``addr`` on the link."""

    name: str
    ns: str
    dev: str
    addr: str


class TwoHosts:
    """The rt and linux hosts as namespaces joined by a veth pair; a context manager."""

    def __init__(self) -> None:
        n = next(_count)
        tag = f"{PREFIX}{os.getpid()}-{n}"
        short = f"{os.getpid() % 100000:05d}{n % 100:02d}"
        self.rt = Host("rt", f"{tag}-rt", f"rm{short}r", RT_ADDR)
        self.linux = Host("linux", f"{tag}-linux", f"rm{short}l", LINUX_ADDR)
        self._made: list[str] = []
        self._closed = False

    @property
    def hosts(self) -> tuple[Host, Host]:
        return self.rt, self.linux

    def host(self, name: str) -> Host:
        for h in self.hosts:
            if h.name == name:
                return h
        raise NetnsError(f"no host {name!r}: rt or linux")

    def create(self) -> TwoHosts:
        """Make both namespaces and the link (raises NetnsError, having removed what it made)."""
        sweep_stale()
        atexit.register(self.close)
        try:
            for h in self.hosts:
                _ip("netns", "add", h.ns)
                self._made.append(h.ns)
                _ip("-n", h.ns, "link", "set", "lo", "up")
            _ip("link", "add", self.rt.dev, "type", "veth", "peer", "name", self.linux.dev)
            for h in self.hosts:
                _ip("link", "set", h.dev, "netns", h.ns)
                _ip("-n", h.ns, "addr", "add", f"{h.addr}/{PREFIX_LEN}", "dev", h.dev)
            self.link(True)
        except BaseException:
            self.close()
            raise
        return self

    def argv(self, host: str, argv: list[str]) -> list[str]:
        """``argv`` run on ``host`` (``ip netns exec``: the same pid, the host's network)."""
        return ["ip", "netns", "exec", self.host(host).ns, *argv]

    def link(self, up: bool) -> None:
        """Set the inter-host link up or down (both ends): down is a partition."""
        for h in self.hosts:
            _ip("-n", h.ns, "link", "set", h.dev, "up" if up else "down")

    def link_up(self) -> bool:
        out = _ip("-n", self.rt.ns, "link", "show", self.rt.dev).stdout
        return ",UP" in out or "<UP" in out

    def pids(self, host: str) -> list[int]:
        """Processes running in ``host``'s namespace."""
        r = _ip("netns", "pids", self.host(host).ns, check=False)
        return [int(p) for p in r.stdout.split() if p.isdigit()]

    def close(self) -> None:
        """Kill what runs in the namespaces, delete them (idempotent; never raises)."""
        if self._closed:
            return
        self._closed = True
        _remove(self._made)
        self._made = []

    def __enter__(self) -> TwoHosts:
        return self.create()

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _remove(namespaces: list[str]) -> None:
    for ns in namespaces:
        r = _ip("netns", "pids", ns, check=False)
        pids = [int(p) for p in r.stdout.split() if p.isdigit()]
        for p in pids:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + 5.0
        while pids and time.monotonic() < deadline:
            pids = [p for p in pids if _exists(p)]
            time.sleep(0.02)
        _ip("netns", "del", ns, check=False)


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - not ours
        return True
    try:  # a zombie (killed, not yet reaped by its parent) counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return False


def sweep_stale() -> list[str]:
    """Delete the namespaces of this tool whose creating process is gone; returns their names."""
    r = _ip("netns", "list", check=False)
    stale = []
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.fullmatch(rf"{re.escape(PREFIX)}(\d+)-\d+-(rt|linux)", name)
        if m and not _alive(int(m.group(1))):
            stale.append(name)
    _remove(stale)
    return stale


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    return True
