"""Reference paths p(s), s in [0, 1], with p'(s) = dp/ds and arc length (docs/method.md, "Gripper control").

Every path is a small frozen class; ``p(s)`` [m] and ``dp(s)`` [m] (per unit s) are pure.
Positions are world-frame with z measured from shoulder height (docs/method.md, "Frames and notation").
The height restriction |z| <= sqrt(R_UG^2 - R_LG^2) is checked by the scenario loader
with :meth:`Path.max_abs_z`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from common.errors import ParamError


class Path(ABC):
    """Base of every path: subclasses give ``p(s)`` and ``dp(s)``; the rest is derived."""

    closed = False  #: True when p(1) == p(0) and the path may be repeated

    @abstractmethod
    def p(self, s: float) -> np.ndarray:
        """Point p(s) [m], world frame, s in [0, 1]."""

    @abstractmethod
    def dp(self, s: float) -> np.ndarray:
        """Derivative p'(s) = dp/ds [m per unit s]."""

    def speed(self, s: float) -> float:
        """||p'(s)|| [m per unit s]."""
        d = self.dp(s)
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])

    def sample(self, n: int = 200) -> np.ndarray:
        """(n, 3) points [m] at evenly spaced s."""
        return np.array([self.p(s) for s in np.linspace(0.0, 1.0, n)])

    @property
    def arc_length(self) -> float:
        """Arc length [m] (Simpson's rule on ||p'(s)||, 1000 intervals)."""
        s = np.linspace(0.0, 1.0, 1001)
        v = np.array([self.speed(x) for x in s])
        return float((v[0] + v[-1] + 4 * v[1:-1:2].sum() + 2 * v[2:-1:2].sum()) / 3000.0)

    def resume_at(self, point: np.ndarray, tol: float, n: int = 1000) -> float:
        """Where a (re)started follower takes up the path from ``point`` [m]: the point nearest ``point`` on the
        first stretch of the path within ``tol`` [m] of it; 0 when no point is that near.

        s* = argmin over the first run of {s_k : ||p(s_k) - point|| <= tol} of ||p(s_k) - point||,  s_k = k / n

        The first stretch, not the nearest point overall: a closed path is near its start at both ends, and a
        follower standing at p(0) begins at 0.
        """
        s = np.linspace(0.0, 1.0, n + 1)
        d = np.linalg.norm(np.array([self.p(x) for x in s]) - np.asarray(point, dtype=float), axis=1)
        near = d <= tol
        if not near.any():
            return 0.0
        i = int(np.argmax(near))
        j = i + int(np.argmin(near[i:])) if not near[i:].all() else n + 1
        return float(s[i + int(np.argmin(d[i:j]))])

    def max_abs_z(self) -> float:
        """Largest |z| [m] along the path (sampled)."""
        return float(np.max(np.abs(self.sample(400)[:, 2])))


def _vec3(name: str, v: tuple[float, ...]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParamError(f"{name} must be 3 finite numbers (x, y, z) [m], got {v!r}")
    return a


@dataclass(frozen=True)
class Line(Path):
    """Straight line p(s) = start + s (end - start)."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]

    def __post_init__(self) -> None:
        if np.allclose(_vec3("line.start", self.start), _vec3("line.end", self.end)):
            raise ParamError("line: start and end must differ")

    def p(self, s: float) -> np.ndarray:
        a, b = np.asarray(self.start, dtype=float), np.asarray(self.end, dtype=float)
        return a + s * (b - a)

    def dp(self, s: float) -> np.ndarray:
        return np.asarray(self.end, dtype=float) - np.asarray(self.start, dtype=float)


@dataclass(frozen=True)
class Circle(Path):
    """Horizontal circle: p(s) = c + r (cos phi, sin phi, 0), phi = phi0 + 2 pi turns s, at height c_z."""

    centre: tuple[float, float, float]
    radius: float
    turns: float = 1.0
    phase: float = 0.0  #: [rad] phi0

    def __post_init__(self) -> None:
        _vec3("circle.centre", self.centre)
        if not (self.radius > 0 and self.turns != 0 and math.isfinite(self.turns)):
            raise ParamError("circle: radius must be > 0 and turns non-zero")
        object.__setattr__(self, "closed", float(self.turns).is_integer())

    def p(self, s: float) -> np.ndarray:
        phi = self.phase + 2 * math.pi * self.turns * s
        c = self.centre
        return np.array([c[0] + self.radius * math.cos(phi), c[1] + self.radius * math.sin(phi), c[2]])

    def dp(self, s: float) -> np.ndarray:
        phi = self.phase + 2 * math.pi * self.turns * s
        k = 2 * math.pi * self.turns * self.radius
        return np.array([-k * math.sin(phi), k * math.cos(phi), 0.0])


@dataclass(frozen=True)
class Sine(Path):
    """Planar sine along x: p(s) = (x0 + L s, y0 + A sin(2 pi L s / lambda), height)."""

    start: tuple[float, float]
    amplitude: float  #: [m] A
    wavelength: float  #: [m] lambda
    length: float  #: [m] L, extent along x (not the arc length)
    height: float = 0.0  #: [m] z

    def __post_init__(self) -> None:
        if not (self.wavelength > 0 and self.length > 0 and math.isfinite(self.amplitude)):
            raise ParamError("sine: wavelength and length must be > 0, amplitude finite")

    def p(self, s: float) -> np.ndarray:
        x = self.length * s
        y = self.start[1] + self.amplitude * math.sin(2 * math.pi * x / self.wavelength)
        return np.array([self.start[0] + x, y, self.height])

    def dp(self, s: float) -> np.ndarray:
        k = 2 * math.pi / self.wavelength
        return np.array([self.length, self.amplitude * k * self.length * math.cos(k * self.length * s), 0.0])

    def max_abs_z(self) -> float:
        return abs(self.height)


@dataclass(frozen=True)
class Polyline(Path):
    """Piecewise-linear path through ``points`` (x, y, z) [m], s proportional to arc length."""

    points: tuple[tuple[float, float, float], ...]
    _cum: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.points) < 2:
            raise ParamError("polyline: needs at least 2 points")
        pts = np.array([_vec3(f"polyline.points[{i}]", p) for i, p in enumerate(self.points)])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(seg == 0):
            raise ParamError("polyline: consecutive points must differ")
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        object.__setattr__(self, "_cum", cum / cum[-1])
        object.__setattr__(self, "_pts", pts)
        object.__setattr__(self, "_L", float(cum[-1]))
        object.__setattr__(self, "closed", bool(np.allclose(pts[0], pts[-1])))

    def _seg(self, s: float) -> int:
        return int(min(max(np.searchsorted(self._cum, s, side="right") - 1, 0), len(self._cum) - 2))

    def p(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), 1.0)
        i = self._seg(s)
        pts = self._pts  # type: ignore[attr-defined]
        t = (s - self._cum[i]) / (self._cum[i + 1] - self._cum[i])
        return pts[i] + t * (pts[i + 1] - pts[i])

    def dp(self, s: float) -> np.ndarray:
        i = self._seg(min(max(s, 0.0), 1.0))
        pts = self._pts  # type: ignore[attr-defined]
        return (pts[i + 1] - pts[i]) / (self._cum[i + 1] - self._cum[i])

    def max_abs_z(self) -> float:
        return float(np.max(np.abs(self._pts[:, 2])))  # type: ignore[attr-defined]
