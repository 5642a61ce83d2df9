"""When the IK keeps refusing the reference: reseed once, then hold C = 0 (``ik_blocked``).

The arm's Cartesian step asks the IK for set-points each 1/65 s (``rt_arm.gripper.joint_setpoints``). A refusal
(no solution within joint limits, or a branch switch larger than ``ArmParams.max_joint_step``) keeps the previous
set-points. Two reasons call for something more when refusals last:

- the base pose jumped (a restarted plant is back at its start pose): the commanded gripper is now out of reach,
  and restarting the command from the measured pose fixes it (*reseed*, after ``reseed_after`` [s]);
- the reference lies where the arm cannot follow it (across joint 1's blocked sector behind the shoulder, seen in
  long ``loop`` runs): no reseed helps, and reseeding every ``reseed_after`` is a storm (441 in one run). After
  ``blocked_after`` [s] of refusals the arm is *blocked*: it holds C = 0, so the reference waits (what the paper's
  C is for) and the base's heading behaviour (``base_host.heading``) can turn the reference back into reach.

Rule, with t_r [s] the time the IK has refused the reference without a success in between::

    reseed  at the step t_r first reaches reseed_after   (once per episode of refusals, never again until a success)
    blocked while t_r >= blocked_after                   (C = 0; ``entered`` on the step it starts)

One success ends the episode (t_r = 0, not blocked). Pure state, no clock: the node passes its Cartesian period.
"""

from __future__ import annotations

from typing import NamedTuple

RESEED_AFTER_S = 0.2  #: [s] IK refusing the command this long restarts it from the measured pose (once)
BLOCKED_AFTER_S = 0.5  #: [s] IK refusing the command this long: the arm is blocked, C = 0


class Verdict(NamedTuple):
    """What the node does after one IK answer."""

    reseed: bool  #: restart the command from the measured pose now
    blocked: bool  #: hold C = 0 this step
    entered: bool  #: this step started a blocked episode (count it once)


class IkBlock:
    """The refusal episode of the arm's IK (module docstring): ``update(refused, dt)`` each Cartesian step."""

    def __init__(self, reseed_after: float = RESEED_AFTER_S, blocked_after: float = BLOCKED_AFTER_S) -> None:
        if not 0.0 < reseed_after <= blocked_after:
            raise ValueError(f"IkBlock: need 0 < reseed_after <= blocked_after, got {reseed_after}, {blocked_after}")
        self.reseed_after, self.blocked_after = reseed_after, blocked_after
        self.t_refused = 0.0  #: [s] refusals since the last success
        self.reseeded = False  #: this episode has had its reseed
        self.blocked = False

    def update(self, refused: bool, dt: float) -> Verdict:
        """One IK answer (``refused``: no new set-points) after a Cartesian step of ``dt`` [s]."""
        if not refused:
            self.reset()
            return Verdict(False, False, False)
        self.t_refused += dt
        # a hair of slack: k steps of dt summed in floating point may fall short of k * dt
        reseed = not self.reseeded and self.t_refused >= self.reseed_after - 1e-9
        self.reseeded = self.reseeded or reseed
        entered = not self.blocked and self.t_refused >= self.blocked_after - 1e-9
        self.blocked = self.blocked or entered
        return Verdict(reseed, self.blocked, entered)

    def reset(self) -> None:
        """End the episode (a success, or the command restarted for another reason, e.g. after the brakes)."""
        self.t_refused, self.reseeded, self.blocked = 0.0, False, False
