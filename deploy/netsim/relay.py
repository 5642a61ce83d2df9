"""A userspace relay on the inter-host link: delay, jitter and stalls (TCP), datagram loss (UDP).

This kernel has no netem and no iptables, so link faults between the two hosts of the two-host
profile come from a relay the linux host's router connects through (``deploy.netsim.netns``, ``deploy.faults.system``):

    router_linux --tcp/udp--> relay (linux host, 127.0.0.1) --veth--> router_rt (rt host, 10.42.0.1)

- **TCP** (``--tcp LISTEN=UPSTREAM``): each accepted connection gets its own upstream connection; every
  chunk read in either direction is written out at ``t_read + delay + U(0, jitter)``, never before the
  chunk ahead of it (a byte stream keeps its order, so jitter bunches rather than reorders). A *stall*
  holds everything, queued and new, until it ends, then releases it in a burst.
- **UDP** (``--udp LISTEN=UPSTREAM``): a datagram proxy (one upstream socket per client address) that
  drops each datagram with probability ``loss``, after the same delay and jitter (datagrams may reorder).

With ``--rt-priority`` (where permitted) it runs at SCHED_FIFO: it stands for the network, so the
machine's own load must not pass for the link's delay. The shaping applies to both directions and
changes at run time: one JSON object per line on stdin
(``{"delay": 0.1, "jitter": 0.05}``, ``{"loss": 0.3}``, ``{"stall": 1.5}`` [s from now], ``{"stats": true}``),
answered by one JSON line on stdout with the shaping in force and the counters (bytes and datagrams
in/out per direction, datagrams lost, connections). ``{"ready": ...}`` is printed once listening.

    python -m deploy.netsim.relay --tcp 127.0.0.1:7450=10.42.0.1:7445 --udp 127.0.0.1:7451=10.42.0.1:7447

:class:`RelayProcess` runs it as a child (optionally in a namespace) and drives it from Python.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import queue
import random
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass

CONNECT_TIMEOUT_S = 2.0  #: [s] the upstream connect of one accepted TCP connection


@dataclass
class Shaping:
    """What the relay does to traffic: ``delay`` [s] and uniform ``jitter`` [s] one way, ``loss`` (UDP)."""

    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0

    def update(self, cmd: dict) -> None:
        for k in ("delay", "jitter", "loss"):
            if k in cmd:
                v = float(cmd[k])
                if not (v >= 0 and (k != "loss" or v < 1)):
                    raise ValueError(f"{k} must be >= 0 (loss in [0, 1)), got {v}")
                setattr(self, k, v)


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _pair(text: str) -> tuple[tuple[str, int], tuple[str, int]]:
    a, sep, b = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected LISTEN_HOST:PORT=UPSTREAM_HOST:PORT, got {text!r}")
    return _addr(a), _addr(b)


class Relay:
    """The relay's event-loop side: TCP and UDP forwarders sharing one :class:`Shaping`."""

    def __init__(self, shaping: Shaping | None = None, seed: int = 0) -> None:
        self.sh = shaping or Shaping()
        self.rng = random.Random(seed)
        self.stall_until = 0.0  #: [s] loop time until which nothing is released
        self.stats: Counter[str] = Counter()
        self.loop = asyncio.get_running_loop()

    def _release_time(self, last: float = 0.0) -> float:
        sh = self.sh
        t = self.loop.time() + sh.delay + (self.rng.random() * sh.jitter if sh.jitter else 0.0)
        return max(t, last, self.stall_until)

    def control(self, cmd: dict) -> dict:
        """Apply one control command; returns the reply object."""
        self.sh.update(cmd)
        if "stall" in cmd:
            d = float(cmd["stall"])
            if not d >= 0:
                raise ValueError(f"stall must be >= 0 s, got {d}")
            self.stall_until = max(self.stall_until, self.loop.time() + d)
            self.stats["stalls"] += 1
        return {"ok": True, "t": time.monotonic(), "shaping": asdict(self.sh),
                "stalled_for": max(0.0, self.stall_until - self.loop.time()), "stats": dict(self.stats)}

    # ---------------------------------------------------------------- TCP
    async def tcp(self, listen: tuple[str, int], upstream: tuple[str, int]) -> asyncio.AbstractServer:
        async def serve(cr: asyncio.StreamReader, cw: asyncio.StreamWriter) -> None:
            self.stats["tcp_accepted"] += 1
            try:
                ur, uw = await asyncio.wait_for(asyncio.open_connection(*upstream), CONNECT_TIMEOUT_S)
            except (TimeoutError, OSError):
                self.stats["tcp_connect_failed"] += 1
                cw.close()
                return
            pumps = [asyncio.create_task(self._pump(cr, uw, "up")), asyncio.create_task(self._pump(ur, cw, "down"))]
            try:
                await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
            except asyncio.CancelledError:  # the relay is shutting down
                pass
            finally:
                for t in pumps:
                    t.cancel()
                for w in (cw, uw):
                    w.close()
                self.stats["tcp_closed"] += 1

        return await asyncio.start_server(serve, *listen)

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, way: str) -> None:
        q: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()
        sender = asyncio.create_task(self._release(q, writer, way))
        last = 0.0
        try:
            while True:
                try:
                    data = await reader.read(65536)
                except (ConnectionError, OSError):
                    break
                if not data:
                    break
                self.stats[f"tcp_{way}_bytes_in"] += len(data)
                last = self._release_time(last)
                q.put_nowait((last, data))
        finally:
            q.put_nowait((last, b""))
            await sender

    async def _release(self, q: asyncio.Queue, writer: asyncio.StreamWriter, way: str) -> None:
        while True:
            t, data = await q.get()
            while (wait := max(t, self.stall_until) - self.loop.time()) > 0:
                await asyncio.sleep(min(wait, 0.05))  # a stall ordered meanwhile is seen at the next check
            if not data:
                return
            try:
                writer.write(data)
                await writer.drain()
            except (ConnectionError, OSError):
                return
            self.stats[f"tcp_{way}_bytes_out"] += len(data)

    # ---------------------------------------------------------------- UDP
    async def udp(self, listen: tuple[str, int], upstream: tuple[str, int]) -> None:
        relay = self
        clients: dict[tuple, asyncio.DatagramTransport] = {}

        class Back(asyncio.DatagramProtocol):
            def __init__(self, addr: tuple) -> None:
                self.addr = addr

            def datagram_received(self, data: bytes, _src: tuple) -> None:
                relay._forward(data, "down", lambda d: front.sendto(d, self.addr))

        class Front(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple) -> None:
                up = clients.get(addr)
                if up is None:
                    relay.loop.create_task(open_back(addr, data))
                    return
                relay._forward(data, "up", up.sendto)

        async def open_back(addr: tuple, first: bytes) -> None:
            if addr in clients:
                relay._forward(first, "up", clients[addr].sendto)
                return
            t, _p = await relay.loop.create_datagram_endpoint(lambda: Back(addr), remote_addr=upstream)
            clients[addr] = t
            relay.stats["udp_clients"] += 1
            relay._forward(first, "up", t.sendto)

        front, _ = await self.loop.create_datagram_endpoint(Front, local_addr=listen)

    def _forward(self, data: bytes, way: str, send) -> None:
        self.stats[f"udp_{way}_in"] += 1
        if self.sh.loss and self.rng.random() < self.sh.loss:
            self.stats[f"udp_{way}_lost"] += 1
            return
        self.stats[f"udp_{way}_out"] += 1
        t = self._release_time()
        if t <= self.loop.time():
            send(data)
        else:
            self.loop.call_at(t, self._send_later, data, send)

    def _send_later(self, data: bytes, send) -> None:
        if self.stall_until > self.loop.time():  # a stall ordered after this datagram was scheduled
            self.loop.call_at(self.stall_until, self._send_later, data, send)
            return
        try:
            send(data)
        except OSError:
            self.stats["udp_send_failed"] += 1


async def _main(args: argparse.Namespace) -> None:
    relay = Relay(Shaping(args.delay / 1e3, args.jitter / 1e3, args.loss), seed=args.seed)
    for listen, up in args.tcp:
        await relay.tcp(listen, up)
    for listen, up in args.udp:
        await relay.udp(listen, up)
    print(json.dumps({"ready": True, "tcp": [f"{a[0]}:{a[1]}" for a, _ in args.tcp],
                      "udp": [f"{a[0]}:{a[1]}" for a, _ in args.udp]}), flush=True)
    reader = asyncio.StreamReader()
    await relay.loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    while line := await reader.readline():
        try:
            reply = relay.control(json.loads(line))
        except (ValueError, TypeError, AttributeError) as e:
            reply = {"ok": False, "error": str(e)}
        print(json.dumps(reply), flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.netsim.relay", description=__doc__.split("\n")[0])
    p.add_argument("--tcp", type=_pair, action="append", default=[], help="LISTEN_HOST:PORT=UPSTREAM_HOST:PORT")
    p.add_argument("--udp", type=_pair, action="append", default=[], help="LISTEN_HOST:PORT=UPSTREAM_HOST:PORT")
    p.add_argument("--delay", type=float, default=0.0, help="one-way delay [ms]")
    p.add_argument("--jitter", type=float, default=0.0, help="uniform extra delay [ms]")
    p.add_argument("--loss", type=float, default=0.0, help="UDP datagram loss probability [0, 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority where permitted (0: none)")
    args = p.parse_args(argv)
    if not (args.tcp or args.udp):
        p.error("give at least one --tcp or --udp forward")
    if args.rt_priority:
        try:  # the relay stands for the network: the machine's load must not pass for the link's delay
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, AttributeError) as e:
            print(json.dumps({"notice": f"no SCHED_FIFO for the relay: {e}"}), file=sys.stderr, flush=True)
    try:
        asyncio.run(_main(args))  # ends when stdin closes
    except KeyboardInterrupt:
        pass
    return 0


class RelayProcess:
    """A relay child process (``prefix``: e.g. ``ip netns exec NS``), driven over its stdin / stdout."""

    def __init__(self, tcp: list[tuple[str, str]] = (), udp: list[tuple[str, str]] = (), prefix: list[str] = (),
                 seed: int = 0, log=None, rt_priority: int = 0) -> None:
        argv = [*prefix, sys.executable, "-m", "deploy.netsim.relay", "--seed", str(seed),
                "--rt-priority", str(rt_priority)]
        argv += sum((["--tcp", f"{a}={b}"] for a, b in tcp), [])
        argv += sum((["--udp", f"{a}={b}"] for a, b in udp), [])
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log or None,
                                     text=True, bufsize=1, start_new_session=True)
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True, name="relay-reader").start()
        ready = self._reply(10.0)
        if not ready.get("ready"):
            self.close()
            raise RuntimeError(f"the relay did not start: {ready}")

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self._lines.put(line)
        self._lines.put("")

    def _reply(self, timeout: float) -> dict:
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            return {"ok": False, "error": f"no answer from the relay in {timeout:g} s"}
        return json.loads(line) if line else {"ok": False, "error": f"relay exited ({self.proc.poll()})"}

    def command(self, **cmd) -> dict:
        """Send one control command (delay=, jitter=, loss=, stall=, stats=); returns the relay's reply."""
        self.proc.stdin.write(json.dumps(cmd) + "\n")  # type: ignore[union-attr]
        self.proc.stdin.flush()  # type: ignore[union-attr]
        reply = self._reply(5.0)
        if not reply.get("ok"):
            raise RuntimeError(f"relay command {cmd}: {reply.get('error')}")
        return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # type: ignore[union-attr]
                self.proc.wait(2.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


if __name__ == "__main__":
    raise SystemExit(main())
