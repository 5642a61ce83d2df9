"""The arm controller's switches as command-line flags (``simulate``, ``run``, ``compare``; issue 13).

Each flag overrides one ``[arm]`` field of the scenario (``common.params.ArmParams``); not given, the scenario's
value stands (on in every shipped scenario except ``paper.toml``, which keeps the paper's controller bit for bit).
The options are module-level typer options so the three commands share one definition.
"""

from __future__ import annotations

import dataclasses

import typer

from common.scenario import Scenario

COMPENSATION = typer.Option(None, "--compensation/--no-compensation",
                            help="\\[arm] odometry_compensation: predict the base pose between odometry samples, in "
                            "the arm and the base (default: the scenario's; paper: off).")
FEEDFORWARD = typer.Option(None, "--feedforward/--no-feedforward",
                           help="\\[arm] feedforward: the reference's own step r_dg(k+1) - r_dg(k) in the gripper "
                           "law, the command placed where the base will be 1/cart_hz s on (default: the scenario's; "
                           "paper: off).")
JOINT_FF = typer.Option(None, "--joint-ff/--no-joint-ff",
                        help="\\[arm] joint_ff: PID set-points ramped over each Cartesian period, their velocity "
                        "\\[rad/s] fed forward (default: the scenario's; paper: off).")
ODOM_BLEND = typer.Option(None, "--odom-blend",
                          help="\\[arm] odom_blend_s: each new odometry sample's innovation is blended into the arm's "
                          "base estimate over this long \\[s] (0: at once; with --compensation; default: the "
                          "scenario's, 0.2).")

#: flag name (the keyword of the command function) -> ArmParams field
FIELDS = {"compensation": "odometry_compensation", "feedforward": "feedforward", "joint_ff": "joint_ff",
          "odom_blend": "odom_blend_s"}


def overrides(**flags: bool | float | None) -> dict[str, dict]:
    """The given flags (None: not given) as scenario overrides ``{"arm": {field: value}}`` (empty: none given);
    keywords are the keys of :data:`FIELDS`."""
    arm = {FIELDS[k]: v for k, v in flags.items() if v is not None}
    return {"arm": arm} if arm else {}


def apply(sc: Scenario, **flags: bool | float | None) -> Scenario:
    """``sc`` with the given flags (None: unchanged) set in ``[arm]`` (:func:`overrides`). A value ``ArmParams``
    refuses raises its ParamError."""
    changes = overrides(**flags).get("arm")
    if not changes:
        return sc
    return sc.with_params(arm=dataclasses.replace(sc.params.arm, **changes))
