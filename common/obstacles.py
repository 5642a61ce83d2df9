"""Obstacles of the world: small round ones and walls (docs/method.md, "Obstacle avoidance").

The plant ray-casts against them and measures ground-truth clearance; telemetry draws
them with their R_L / R_U field circles. Positions are world-frame [m], planar (x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.errors import ParamError


@dataclass(frozen=True, slots=True)
class CircleObstacle:
    """A small obstacle: a disc of ``radius`` [m] at ``centre`` (x, y) [m]."""

    centre: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        if not (self.radius > 0 and all(math.isfinite(c) for c in self.centre) and len(self.centre) == 2):
            raise ParamError(f"CircleObstacle needs a finite (x, y) centre and radius > 0, got {self}")

    def closest_point(self, p: np.ndarray) -> np.ndarray:
        """Closest point [m] of the obstacle's surface to the planar point ``p``."""
        c = np.asarray(self.centre, dtype=float)
        d = np.asarray(p[:2], dtype=float) - c
        n = math.hypot(d[0], d[1])
        if n == 0.0:
            return c + np.array([self.radius, 0.0])
        return c + d * (self.radius / n)

    def distance(self, p: np.ndarray) -> float:
        """Distance [m] from planar point ``p`` to the surface (negative inside)."""
        return math.hypot(p[0] - self.centre[0], p[1] - self.centre[1]) - self.radius


@dataclass(frozen=True, slots=True)
class WallObstacle:
    """A large obstacle: a wall segment from ``a`` to ``b`` (x, y) [m] of ``thickness`` [m]."""

    a: tuple[float, float]
    b: tuple[float, float]
    thickness: float = 0.1

    def __post_init__(self) -> None:
        if len(self.a) != 2 or len(self.b) != 2 or not all(math.isfinite(c) for c in (*self.a, *self.b)):
            raise ParamError(f"WallObstacle needs finite (x, y) end points, got {self}")
        if self.a == self.b or not self.thickness > 0:
            raise ParamError(f"WallObstacle needs distinct end points and thickness > 0, got {self}")

    def _closest_on_axis(self, p: np.ndarray) -> np.ndarray:
        a = np.asarray(self.a, dtype=float)
        ab = np.asarray(self.b, dtype=float) - a
        t = float(np.clip(np.dot(np.asarray(p[:2], dtype=float) - a, ab) / np.dot(ab, ab), 0.0, 1.0))
        return a + t * ab

    def closest_point(self, p: np.ndarray) -> np.ndarray:
        """Closest point [m] of the wall's surface to the planar point ``p``."""
        c = self._closest_on_axis(p)
        d = np.asarray(p[:2], dtype=float) - c
        n = math.hypot(d[0], d[1])
        if n == 0.0:
            return c
        return c + d * (0.5 * self.thickness / n)

    def distance(self, p: np.ndarray) -> float:
        """Distance [m] from planar point ``p`` to the wall's surface (negative inside)."""
        c = self._closest_on_axis(p)
        return math.hypot(p[0] - c[0], p[1] - c[1]) - 0.5 * self.thickness


Obstacle = CircleObstacle | WallObstacle


def pair_distance(o1: Obstacle, o2: Obstacle) -> float:
    """Smallest surface-to-surface distance [m] between two obstacles (walls sampled along their axis)."""
    def samples(o: Obstacle) -> list[np.ndarray]:
        if isinstance(o, CircleObstacle):
            return [np.asarray(o.centre, dtype=float)]
        a, b = np.asarray(o.a, dtype=float), np.asarray(o.b, dtype=float)
        n = max(2, int(np.linalg.norm(b - a) / 0.01) + 1)
        return [a + (b - a) * t for t in np.linspace(0.0, 1.0, n)]

    def inflate(o: Obstacle) -> float:
        return o.radius if isinstance(o, CircleObstacle) else 0.5 * o.thickness

    best = math.inf
    for p in samples(o1):
        best = min(best, o2.distance(p) - inflate(o1))
    return best
