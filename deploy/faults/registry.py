"""The fault registry: :func:`fault` registers a procedure in :data:`FAULTS` with its layout and the behaviour
docs/design.md expects ("Safety behaviour"), and :data:`SCENARIO_TOML` is the suite's workload.

The expectations:

- plant: no accepted torque for 50 plant ticks (every tick counted, the catch-up ticks included) -> brakes,
  latched until a fresh torque; no base command for three base periods (1.5 s) -> the base decelerates to rest;
- rt_arm: odometry older than 0.5 s -> C = 0 and hold; joint state lost -> brake requests;
- base_host: gripper reference, scan or odometry older than 0.5 s -> zero velocity;
- every node: bad input is a counted drop with a rate-limited warning naming topic and reason,
  never a crash; valid input is not lost.

And, after every fault, from ground truth: no contact with an obstacle, the base never moves on
a base command older than the plant's timeout plus the time to decelerate ("never blind"), and the true gripper stays
within its excursion bound of the arm's reference (deploy/report/excursion.py) from 1 s before the fault to 2 s after
the recovery.

The catalogue registers itself here: :mod:`deploy.faults.mesh` (loopback mesh: bad input, duplicates, stamps,
out-of-range values, stale odometry, SIGSTOP and kill -9 of every process) and :mod:`deploy.faults.net` (two hosts
in network namespaces: partitions, delay and jitter, stalls, router crashes; loss over UDP; and the plant's stalls
there and in the secured profile). Every row also judges the gripper's excursion (:meth:`Trial.excursion`). The runner
(:mod:`deploy.faults.runner`) imports the catalogue and runs it; this module imports none of it.

The workload (:data:`SCENARIO_TOML`): a 10 m line past three small obstacles with a brisk reference, so the
base is moving (0.07 to 0.1 m/s) when a fault hits, and R_L kept 0.1 m above the base's radius, so that
contact is a fault and not a near miss; about 130 s to complete. The laser localisation is on (the obstacles are
its landmarks), so every fault also hits ``base/pose_est`` and the correction the arm and the base apply; without
it the odometry's drift (14 cm at the end of the line) would put the true gripper error at about 80 mm RMS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from deploy.faults.check import Trial

LAYOUTS = ("mesh", "tcp", "udp", "secure")

#: the fault suite's scenario: a 10 m line past three small obstacles near the base's track, a brisk
#: reference (the base moves at 0.07 to 0.1 m/s most of the way), about 130 s to complete
SCENARIO_TOML = """\
# Written by deploy/faults/registry.py: the fault suite's scenario. R_L, R_U above the paper's so that the
# obstacle field keeps 0.1 m between the base's footprint (radius 0.3 m) and an obstacle: contact is a real fault.
name = "fault"
description = "10 m line past three small obstacles, brisk reference: the fault suite's workload"
seed = 7
duration = 300.0

[path]
type = "line"
start = [0.0, 0.0, 0.0]
end = [10.0, 0.0, 0.0]

[[obstacles]]
type = "circle"
centre = [1.5, -0.15]
radius = 0.1

[[obstacles]]
type = "circle"
centre = [4.0, -0.15]
radius = 0.1

[[obstacles]]
type = "circle"
centre = [6.5, -0.15]
radius = 0.1

[start]
base = [0.0, -0.6, 0.0]

[paper]
v_ref = 0.1
R_L = 0.4
R_U = 0.7

[localisation]
landmarks = true  # the laser localisation against the three obstacles, as in the shipped scenarios
"""


def write_scenario(directory: Path) -> Path:
    """Write :data:`SCENARIO_TOML` as ``directory/fault.toml``; returns the path."""
    p = directory / "fault.toml"
    p.write_text(SCENARIO_TOML, encoding="utf-8")
    return p


@dataclass(frozen=True)
class Fault:
    """One fault: where it runs (``layout``), what docs/design.md expects, and the procedure."""

    name: str
    layout: str
    expected: str
    run: Callable[[Trial], None]
    long: bool = False
    known: str = ""  #: a known defect that keeps this row from holding (reported, not hidden): what and whose


FAULTS: dict[str, Fault] = {}


def fault(name: str, layout: str, expected: str, long: bool = False, known: str = ""):
    """Register the decorated procedure as the fault ``name``."""
    if layout not in LAYOUTS:
        raise ValueError(f"fault {name}: layout must be one of {LAYOUTS}, got {layout!r}")

    def deco(fn: Callable[[Trial], None]) -> Callable[[Trial], None]:
        FAULTS[name] = Fault(name, layout, expected, fn, long, known)
        return fn
    return deco
