"""What ``remanip run`` was asked for (:class:`RunOptions`): read by the topology (:mod:`deploy.run.topology`)
and the launcher (:mod:`deploy.run.launcher`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from deploy.telemetry import RERUN_PORT

#: SCHED_FIFO priority of the 1 kHz loops (plant, arm) with --rt: the highest of a run
LOOP_PRIORITY = 50
#: SCHED_FIFO priorities with --rt: the 1 kHz loops first; the 2 Hz base below them, still above every ordinary
#: process, so a busy machine cannot starve obstacle avoidance (measured: a starved base let the base into R_L);
#: the telemetry bridge lowest (measured: starved, it paired ground truth with gripper references received
#: seconds later, and recorded a 0.1 m "error" the arm never had)
RT_PRIORITY = {"plant": LOOP_PRIORITY, "arm": LOOP_PRIORITY, "base": 40, "telemetry": 20, "gateway": 20}


@dataclass
class RunOptions:
    """Everything ``remanip run`` was asked for."""

    scenario_arg: str  #: shipped name or file, as given to the children
    duration: float | None = None  #: [s] wall time after every node is alive; None: the scenario's
    record: Path | None = None
    viewer: str = "none"  #: spawn | serve | none
    rerun_port: int = RERUN_PORT
    rt: bool = False
    port: int | None = None  #: first mesh port; None: a random free run of ports
    robot: str = "xr4000"
    two_host: bool = False  #: the two-host profile on loopback: one router per "host"
    secure: Path | None = None  #: the secured profile (mutual TLS, access control) with its certificates here
    lowlatency: bool = False
    restart: str = "never"
    max_restarts: int = 3
    startup_timeout: float = 60.0  #: [s] for every node to be alive
    stop_timeout: float = 10.0  #: [s] per stop stage before SIGKILL
    status_every: float | None = None  #: [s] between status lines; None: 0.5 on a terminal, else 5
    seed: int | None = None  #: noise seed given to every node; None: the scenario's
    #: with ``record``: every message of the bus in ``record/bus.mcap`` (deploy.bag.record; on by default in the CLI)
    bus: bool = False
