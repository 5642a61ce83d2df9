"""One exception tree for remanip (docs/style.md, habit 6).

Every error the project raises on purpose derives from :class:`RemanipError`, so a
CLI can catch user errors in one place and print them without a traceback.
"""

from __future__ import annotations


class RemanipError(Exception):
    """Root of every error remanip raises on purpose."""


class ParamError(RemanipError, ValueError):
    """A parameter value breaks a rule (ordering, sign, range)."""


class ScenarioError(RemanipError, ValueError):
    """A scenario file is refused. The message names the field and the rule."""

    def __init__(self, field: str, rule: str, source: str = "") -> None:
        self.field = field
        self.rule = rule
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {rule}")


class MessageError(RemanipError, ValueError):
    """A message on the bus failed validation; nodes count it and drop it.

    ``reason`` is a short machine-readable tag (``"version"``, ``"field"``, ``"type"``,
    ``"length"``, ``"nonfinite"``, ``"size"``, ``"format"``) used as a drop-counter key.
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


class KinematicsError(RemanipError, ValueError):
    """Base of the inverse-kinematics failures."""


class UnreachableError(KinematicsError):
    """The target lies outside the arm's reachable workspace."""


class SingularError(KinematicsError):
    """The target lies on a singularity (wrist centre on the joint-1 axis, full stretch, q5 = 0)."""


class JointLimitError(KinematicsError):
    """Every solution of the target violates a joint limit."""


class BusError(RemanipError, RuntimeError):
    """The transport cannot be opened or used as configured."""
