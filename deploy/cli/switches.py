"""The controllers' switches as command-line flags (``simulate``, ``run``, ``compare``).

Each flag overrides one field of a scenario section (``[arm]``: ``common.params.ArmParams``; ``[base]``:
``BaseParams``; ``[localisation]``: ``LocalisationParams``); not given, the scenario's value stands (on in every
shipped scenario except ``paper.toml``, which keeps the paper's controller bit for bit, and, for ``--landmarks``,
``wall.toml``). The options are module-level typer options so the commands share one definition (``compare``
takes the arm's; ``simulate`` and ``run`` all of them).
"""

from __future__ import annotations

import dataclasses

import typer

from common.scenario import Scenario

COMPENSATION = typer.Option(None, "--compensation/--no-compensation",
                            help="[arm] odometry_compensation: predict the base pose between odometry samples, in "
                            "the arm and the base (default: the scenario's; paper: off).")
FEEDFORWARD = typer.Option(None, "--feedforward/--no-feedforward",
                           help="[arm] feedforward: the reference's own step r_dg(k+1) - r_dg(k) in the gripper "
                           "law, the command placed where the base will be 1/cart_hz s on (default: the scenario's; "
                           "paper: off).")
JOINT_FF = typer.Option(None, "--joint-ff/--no-joint-ff",
                        help="[arm] joint_ff: PID set-points ramped over each Cartesian period, their velocity "
                        "[rad/s] fed forward (default: the scenario's; paper: off).")
ODOM_BLEND = typer.Option(None, "--odom-blend",
                          help="[arm] odom_blend_s: each new odometry sample's innovation is blended into the arm's "
                          "base estimate over this long [s] (0: at once; with --compensation; default: the "
                          "scenario's, 0.2).")

HEADING = typer.Option(None, "--heading/--no-heading",
                       help="[base] heading_control: turn the base (at most [base] omega_max, 0.3 rad/s) to keep "
                       "the reference inside joint 1's sector (default: the scenario's; paper: off).")

LANDMARKS = typer.Option(None, "--landmarks/--no-landmarks",
                         help="[localisation] landmarks: correct the odometry from the laser against the scenario's "
                         "known obstacles (default: the scenario's; paper, wall: off).")

#: flag name (the keyword of the command function) -> (scenario section, field)
FIELDS = {"compensation": ("arm", "odometry_compensation"), "feedforward": ("arm", "feedforward"),
          "joint_ff": ("arm", "joint_ff"), "odom_blend": ("arm", "odom_blend_s"),
          "heading": ("base", "heading_control"), "landmarks": ("localisation", "landmarks")}


def overrides(**flags: bool | float | None) -> dict[str, dict]:
    """The given flags (None: not given) as scenario overrides ``{section: {field: value}}`` (empty: none given);
    keywords are the keys of :data:`FIELDS`."""
    out: dict[str, dict] = {}
    for k, v in flags.items():
        if v is not None:
            section, field = FIELDS[k]
            out.setdefault(section, {})[field] = v
    return out


def apply(sc: Scenario, **flags: bool | float | None) -> Scenario:
    """``sc`` with the given flags (None: unchanged) set in their sections (:func:`overrides`). A value the
    parameter class refuses raises its ParamError."""
    changes = overrides(**flags)
    if not changes:
        return sc
    return sc.with_params(**{s: dataclasses.replace(getattr(sc.params, s), **f) for s, f in changes.items()})
