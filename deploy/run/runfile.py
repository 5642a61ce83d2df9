"""Finding a running system: the run file ``remanip run`` writes, and the bus options of a tool that joins it.

While a run is up, its launcher keeps ``<RUN_DIR>/<robot>.json``: the robot name, the launcher's pid, the
topology's ports and the bus arguments of a process that joins from outside (:meth:`Topology.attach_args`),
the scenario, the start time, and the public endpoint a client with Zenoh's default configuration connects to
(``public``: :mod:`deploy.run.gateway`). It is removed when the run ends; a file whose pid is gone (a launcher
killed with SIGKILL) is stale and ignored. ``RUN_DIR`` is ``$XDG_RUNTIME_DIR/remanip/runs`` when that
variable names a directory, else ``<tmp>/remanip-<uid>/runs``; ``REMANIP_RUN_DIR`` overrides both.

Tools that join a system (``remanip telemetry``, ``topic``, ``top``, ``fault inject``) take their bus from
:func:`join_bus`: explicit ``--port`` / ``--zenoh`` / ``--connect`` win; otherwise the live run file of
``--robot``; otherwise the default mesh port (:data:`common.zenoh_config.DEFAULT_PORT`), where
nodes started by hand (``remanip plant`` ...) listen.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from common.zenoh_config import DEFAULT_PORT
from deploy.run.process import BusOptions


def run_dir() -> Path:
    """The directory of the run files (not created here)."""
    if os.environ.get("REMANIP_RUN_DIR"):
        return Path(os.environ["REMANIP_RUN_DIR"])
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and Path(xdg).is_dir():
        return Path(xdg) / "remanip" / "runs"
    return Path(tempfile.gettempdir()) / f"remanip-{os.getuid()}" / "runs"


def path_of(robot: str) -> Path:
    return run_dir() / f"{robot}.json"


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's live process
        return True
    return True


def write(robot: str, attach_args: list[str], ports: dict[str, int], scenario: str, kind: str,
          public: str | None = None) -> Path:
    """Write the run file of this process's run of ``robot`` (atomically); returns its path. ``public``: the
    gateway's endpoint, for clients with Zenoh's default configuration (deploy.run.gateway)."""
    p = path_of(robot)
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    record = {"robot": robot, "pid": os.getpid(), "attach_args": attach_args, "ports": ports, "kind": kind,
              "scenario": scenario, "started": time.time(), "public": public}
    tmp = p.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(p)
    return p


def remove(robot: str) -> None:
    """Remove the run file of ``robot`` if this process wrote it (a newer run's file is left alone)."""
    rec = read(robot, live_only=False)
    if rec is not None and rec.get("pid") == os.getpid():
        path_of(robot).unlink(missing_ok=True)


def read(robot: str, live_only: bool = True) -> dict | None:
    """The run file of ``robot``, or None: none, unreadable, or (``live_only``) its launcher is gone."""
    try:
        rec = json.loads(path_of(robot).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("pid"), int) or not isinstance(rec.get("attach_args"), list):
        return None
    if live_only and not pid_alive(rec["pid"]):
        return None
    return rec


def bus_from_args(robot: str, args: list[str]) -> BusOptions:
    """BusOptions from ``--port N`` / ``--zenoh P --connect E...`` as :meth:`Topology.attach_args` writes them."""
    port, profile, connect, low = DEFAULT_PORT, None, [], False
    it = iter(args)
    for a in it:
        if a == "--lowlatency":  # the run's transport: a joiner must use it (common.zenoh_config.JOINER)
            low = True
        elif a == "--port":
            port = int(next(it))
        elif a == "--zenoh":
            profile = next(it)
        elif a == "--connect":
            connect.append(next(it))
    return BusOptions(robot=robot, profile=profile, port=port, connect=tuple(connect) or None, lowlatency=low)


def join_bus(robot: str, port: int | None = None, zenoh: str | None = None, connect: list[str] | None = None,
             listen: list[str] | None = None, lowlatency: bool = False) -> tuple[BusOptions, str]:
    """The bus of a tool joining ``robot``'s system, and a line saying where it came from (see the module doc)."""
    if port is not None or zenoh or connect or listen:
        return (BusOptions(robot=robot, profile=zenoh, port=port if port is not None else DEFAULT_PORT,
                           listen=tuple(listen) if listen else None, connect=tuple(connect) if connect else None,
                           lowlatency=lowlatency), "as given")  # the caller says nothing more
    rec = read(robot)
    if rec is not None:
        b = bus_from_args(robot, [str(a) for a in rec["attach_args"]])
        b = BusOptions(robot=b.robot, profile=b.profile, port=b.port, connect=b.connect,
                       lowlatency=lowlatency or b.lowlatency)
        return b, f"the run of {robot} (pid {rec['pid']}, {' '.join(map(str, rec['attach_args']))}; {path_of(robot)})"
    return (BusOptions(robot=robot, port=DEFAULT_PORT, lowlatency=lowlatency),
            f"no run of {robot} in {run_dir()}: the default mesh port {DEFAULT_PORT}")
