"""Where telemetry goes: an .rrd file, a gRPC server for remote viewers, a spawned viewer, a running viewer.

A :class:`Sink` says which (any combination); :func:`open_recording` turns it into a
``rerun.RecordingStream`` of its own (several can coexist in one process) carrying the remanip
blueprint. Nothing listens beyond 127.0.0.1 unless ``bind`` says so (docs/design.md, "Zenoh
deployment"): the gRPC server binds ``bind``, and a spawned viewer is started by us with
``--bind 127.0.0.1`` rather than by ``rr.spawn`` (which listens on every interface).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from common.errors import BusError
from common.scenario import Scenario
from deploy.telemetry import RERUN_PORT
from deploy.telemetry.blueprint import blueprint

APP_ID = "remanip"


@dataclass(frozen=True)
class Sink:
    """Where a bridge logs; none of them set: a disabled stream that costs nothing.

    ``save``: an .rrd file. ``serve``: a gRPC server on ``bind``:``port`` that viewers connect to
    (``rerun --connect rerun+http://HOST:PORT/proxy``); it buffers up to ``server_memory`` for late
    viewers. ``spawn``: a local viewer window (needs a display) on port ``port`` (``port + 1`` when
    also serving). ``connect``: the gRPC url of a viewer already running.
    """

    save: Path | str | None = None
    serve: bool = False
    spawn: bool = False
    connect: str | None = None
    port: int = RERUN_PORT
    bind: str = "127.0.0.1"
    server_memory: str = "1GiB"

    @property
    def url(self) -> str:
        """The url a viewer connects to when serving."""
        return f"rerun+http://{self.bind}:{self.port}/proxy"

    @property
    def enabled(self) -> bool:
        return bool(self.save or self.serve or self.spawn or self.connect)


def have_display() -> bool:
    """True when a viewer window could open (X11 / Wayland on Linux; assumed elsewhere)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_binary() -> str:
    """The ``rerun`` executable beside this Python, or on PATH; raises BusError if there is none."""
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        raise BusError("no `rerun` viewer executable found (pip install rerun-sdk provides one)")
    return found


def spawn_viewer(port: int) -> subprocess.Popen:
    """Start a detached Rerun viewer listening on 127.0.0.1:``port``; raises BusError without a display."""
    if not have_display():
        raise BusError("no display to spawn a Rerun viewer on (DISPLAY / WAYLAND_DISPLAY unset): use --serve "
                       "and `rerun --connect rerun+http://HOST:PORT/proxy` where there is one, or --save FILE.rrd")
    return subprocess.Popen([rerun_binary(), "--bind", "127.0.0.1", "--port", str(port)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _check_port(bind: str, port: int) -> None:
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError as e:
            raise BusError(f"cannot serve telemetry on {bind}:{port}: {e.strerror or e} (another port?)") from None


def open_recording(sink: Sink, scenario: Scenario | None = None, recording_id: str | None = None) -> rr.RecordingStream:
    """A RecordingStream logging to ``sink`` with the remanip blueprint; raises BusError if it cannot."""
    rid = recording_id or f"{scenario.name if scenario else APP_ID}-{uuid.uuid4().hex[:12]}"
    if not sink.enabled:
        return rr.RecordingStream(APP_ID, recording_id=rid, default_enabled=False, send_properties=False)
    try:
        return _open(sink, scenario, rid)
    except BusError:
        raise
    except Exception as e:  # rerun raises RuntimeError / ValueError for a bad path, port or url; mkdir OSError
        raise BusError(f"cannot open the Rerun sink {sink}: {e}") from None


def _open(sink: Sink, scenario: Scenario | None, rid: str) -> rr.RecordingStream:
    sinks: list = []
    if sink.spawn:
        port = sink.port + 1 if sink.serve else sink.port
        spawn_viewer(port)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    if sink.save:
        Path(sink.save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(sink.save)))
    if sink.serve:
        _check_port(sink.bind, sink.port)  # the SDK only logs an error for a busy port, and serves nothing
        sinks.append(rr.GrpcServerSink(bind_ip=sink.bind, port=sink.port, server_memory_limit=sink.server_memory))
    if sink.connect:
        sinks.append(rr.GrpcSink(sink.connect))
    rec = rr.RecordingStream(APP_ID, recording_id=rid)
    rec.set_log_time_enabled(False)  # one timeline, sim_time: a recording is the same whenever it was made
    rec.set_log_tick_enabled(False)
    rec.set_sinks(*sinks, default_blueprint=blueprint(scenario))
    return rec
