"""Plausibility of odometry beyond its freshness (docs/design.md, "Safety behaviour"; docs/reliability.md).

A fresh stamp does not make fresh values: an odometry feed that keeps publishing one pose (a hung driver
re-sending its last sample, a frozen encoder count) passes every age check. What gives it away is motion the
pose does not show: the base node knows it has been commanding motion, the arm reads the velocity the
odometry itself reports. :class:`FrozenPose` applies the rule; each node supplies its evidence of motion.
"""

from __future__ import annotations

import math

#: [m/s] a base commanded (or reported) at least this fast is taken to be moving
V_MOVING = 0.01


class FrozenPose:
    """Odometry frozen: the pose has not changed for ``limit_s`` [s] while the base has been moving all along.

    frozen(t) = moving over [t - limit_s, t]  and  pose(t) == pose(t - limit_s)

    Once found frozen it stays so until the pose changes, or for ``retry_s`` [s] (a base that stopped on the
    verdict shows no more motion to judge by; after ``retry_s`` it may move again, and is judged again).
    Times are the receiver's clock.
    """

    __slots__ = ("limit_s", "retry_s", "_pose", "_t_pose", "_t_moving", "_t_frozen")

    def __init__(self, limit_s: float, retry_s: float) -> None:
        self.limit_s, self.retry_s = limit_s, retry_s
        self._pose: tuple[float, ...] | None = None
        self._t_pose = -math.inf  #: when the pose last changed
        self._t_moving: float | None = None  #: since when the base has been moving (None: it is not)
        self._t_frozen: float | None = None  #: when the feed was found frozen (None: it is not)

    def update(self, now: float, pose: tuple[float, ...], moving: bool) -> bool:
        """Feed the latest pose and the evidence of motion at ``now``; returns whether the odometry is frozen."""
        if pose != self._pose:
            self._pose, self._t_pose, self._t_frozen = pose, now, None
        if not moving:
            self._t_moving = None
        elif self._t_moving is None:
            self._t_moving = now
        if self._t_frozen is not None:
            if now - self._t_frozen < self.retry_s:
                return True
            self._t_frozen = None
        if self._t_moving is not None and now - max(self._t_pose, self._t_moving) >= self.limit_s:
            self._t_frozen = now
            return True
        return False
