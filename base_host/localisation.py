"""Laser landmark localisation on the base host: scans and odometry in, corrected pose out.

:class:`Localiser` pairs each scan with the odometry of the same instant and runs the filter of
``base_host.ekf`` with the landmark fits of ``base_host.landmarks``:

- odometry and scan both come from the plant, so their stamps are on one clock; a scan is held until the
  odometry sample at or after its stamp has arrived, and the odometry pose at the scan's stamp is the linear
  interpolation of the two samples around it (no extrapolation through an acceleration);
- the filter predicts with the odometry increment to the scan's instant, fuses the landmarks matched in the
  scan, and predicts on to the odometry sample; the estimate published is the one at that sample, with the
  odometry pose it belongs to: the receiver takes the correction T = est * odom^-1 (``common.pose_correction``)
  and applies it to its own, fresher odometry, so the 0.2 s the estimate lags costs nothing;
- a scan with no landmark matched (none in view, hidden, a scenario without obstacles, a malformed scan) only
  predicts: the filter coasts on odometry and says so (``coast`` count; ``PoseEst.landmarks`` = 0);
- ``PoseEst.matched`` names the landmarks fused since the previous estimate (scenario obstacle indices, for
  the telemetry's 3-D view), at most ``MAX_LANDMARKS`` of them.

Consistency: knowing when not to trust the map. Each scan's fits are associated with the landmarks by distance
(``assoc_m``, ``assoc_rad``: a fit within it is that landmark's measurement, however unlikely), then tested:

- the innovation gate: d^2 = nu^T S^-1 nu with S = H P H^T + R', R' = r_inflate R (the fit's covariance
  inflated; for a wall plus diag(r_floor_m, r_floor_rad)^2, what no line fit of hundreds of points sees: the
  scan's timing, the motion during it), must be at most ``gate`` (chi-square, 2 dof), else the measurement is
  refused (``gate_refused``);
- NIS over a window: the mean of the landmark's last ``nis_window`` d^2 (each clipped at ``gate``, so one wild fit
  cannot tip it alone) above ``nis_max`` is a map mismatch: the landmark disagrees with the map beyond what the
  filter's own uncertainty explains. Its measurements are refused from then on (``mismatch_refused``), and the
  alarm ``map_mismatch`` stands (``mismatch`` is True; ``map_mismatch`` counts its raises). Its window is then
  judged against the pose covariance at the alarm, frozen, so the test does not grow lenient as the filter
  coasts; once a full window is consistent again the landmark is trusted again (``map_mismatch_cleared``).

A refused measurement never reaches the filter, so no drift term (b_s, b_theta) is learned from it; with every
landmark refused the filter coasts: the estimate follows the odometry from the last trusted estimate.

Global localisation (``start_search`` = (m, rad) not zero): the start is known only within that distance and
heading of the odometry's. No estimate goes out until the filter has found itself: a scan (at most one a second,
``GLOBAL_EVERY_S``) is matched against the map over the whole region (``base_host.landmarks.global_match``); a
match that is unique (no distant pose fits nearly as well) and explains at least ``GLOBAL_INLIERS`` of the points
sets the filter's pose, with the grid's resolution as its uncertainty (``global_fix``); otherwise it is tried again
(``global_ambiguous``: one point landmark never pins the rotation about it). Until then the arm and the base run on
their raw odometry.

Counters (``counts``): ``scans`` fused or coasted, ``coast`` scans without a landmark, ``estimates`` published,
``estimates_coast`` those with no landmark fused since the previous one (the filter coasted over that odometry
period: scans without a landmark, or no scan at all, a silent laser), ``matched`` landmark measurements fused,
``update_refused`` measurements the filter refused (singular or non-finite), ``scan_late`` scans older than the
last odometry sample, ``scan_unpaired`` scans dropped for want of odometry
(held more than ``MAX_HELD`` or across an odometry gap longer than ``max_gap``), ``scan_fault`` malformed scans.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from base_host.ekf import EkfNoise, PoseEkf, increment, read_noise
from base_host.landmarks import (
    Map,
    Match,
    global_match,
    match_scan,
    predict_circle,
    predict_wall,
    scan_points,
    segments,
    wrap,
)
from base_host.perception import scan_fault
from common.messages import MAX_LANDMARKS, PoseEst, Scan
from common.params import LocalisationParams

MAX_HELD = 4  #: scans held at most while waiting for the odometry sample after them
GLOBAL_EVERY_S = 1.0  #: [s] global localisation is tried on one scan in this long at most
GLOBAL_INLIERS = 0.5  #: [-] share of a scan's points a global match must put on the map's surfaces
GLOBAL_STEP = (0.02, 0.01)  #: [m, rad] global_match's grid: the std of the pose it sets


def ekf_noise(L: LocalisationParams) -> EkfNoise:
    """The filter's odometry noise model from ``[localisation]`` (``odom_walk``, ``odom_slip``, ``odom_read``; the
    filter's other noise terms keep :class:`~base_host.ekf.EkfNoise`'s values)."""
    return EkfNoise(s_0=float(L.odom_walk[0]), s_th=float(L.odom_walk[1]), r_s=float(L.odom_slip),
                    o_pos=float(L.odom_read[0]), o_th=float(L.odom_read[1]))


def interpolate(a: tuple[float, float, float], b: tuple[float, float, float], f: float) -> tuple[float, float, float]:
    """The pose a fraction ``f`` in [0, 1] of the way from ``a`` to ``b`` (heading along the shorter turn)."""
    return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * wrap(b[2] - a[2]))


@dataclass
class LandmarkCheck:
    """The consistency record of one landmark (module docstring, "Consistency")."""

    d2: deque[float]  #: its last d^2, each clipped at the gate
    mismatch: bool = False  #: it disagrees with the map: its measurements are refused
    P_frozen: np.ndarray | None = field(default=None)  #: (3, 3) pose covariance at the alarm

    def nis(self) -> float:
        """[-] mean d^2 over the window."""
        return sum(self.d2) / len(self.d2) if self.d2 else 0.0


class Localiser:
    """Scans and odometry -> the filtered pose (module docstring). ``lmap``: the landmark map."""

    def __init__(self, lmap: Map, L: LocalisationParams, range_min: float, max_gap: float) -> None:
        self.lmap, self.L, self.range_min, self.max_gap = lmap, L, range_min, max_gap
        self._drift: tuple[np.ndarray, np.ndarray] | None = None  #: (b_s, b_theta) and their covariance to start from
        self.ekf: PoseEkf | None = None
        self.noise = ekf_noise(L)
        self.counts: Counter[str] = Counter()
        self._odom: tuple[float, tuple[float, float, float]] | None = None  #: (stamp, pose) of the last sample
        self._held: list[tuple[float, Scan]] = []
        self._seen = 0  #: landmarks fused since the last estimate
        self._ids: set[int] = set()  #: scenario obstacle indices of those landmarks
        self.last_matches: list[Match] = []  #: the landmarks of the last fused scan (telemetry, tests)
        self.checks: dict[tuple[str, int], LandmarkCheck] = {}  #: consistency per landmark (kind, index)
        self._floor_circle = np.zeros((2, 2))  #: added to a circle's R (none: its fit's covariance is honest)
        self._floor_wall = np.diag([L.r_floor_m, L.r_floor_rad]) ** 2  #: added to a wall's R
        self.localised = not any(v > 0 for v in L.start_search)  #: the filter knows where it is (global search done)
        self._t_global = -math.inf  #: [s] stamp of the last global localisation tried

    def restarted(self) -> "Localiser":
        """A new filter for a new world (a plant restart, base_host.node): the same map and parameters, the pose from
        the next odometry sample on; its counts carried on, and this filter's estimate of the odometry's systematic
        errors (b_s, b_theta, their covariance) to start from: the same wheels."""
        new = Localiser(self.lmap, self.L, self.range_min, self.max_gap)
        new.counts = self.counts
        if self.ekf is not None:
            new._drift = (self.ekf.x[3:].copy(), self.ekf.P[3:, 3:].copy())
        return new

    @property
    def mismatch(self) -> bool:
        """The alarm ``map_mismatch``: some landmark disagrees with the map (module docstring, "Consistency")."""
        return any(c.mismatch for c in self.checks.values())

    def _check(self, m: Match, nu: np.ndarray, H: np.ndarray, R: np.ndarray) -> bool:
        """Test the measurement ``m`` (innovation ``nu``, Jacobian ``H``, inflated noise ``R``) for consistency and
        update its landmark's record; True when it may be fused."""
        assert self.ekf is not None
        L = self.L
        c = self.checks.get((m.kind, m.index))
        if c is None:
            c = self.checks[(m.kind, m.index)] = LandmarkCheck(deque(maxlen=int(L.nis_window)))
        P = c.P_frozen if c.mismatch and c.P_frozen is not None else self.ekf.P[:3, :3]
        try:
            d2 = float(nu @ np.linalg.solve(H @ P @ H.T + R, nu))
        except np.linalg.LinAlgError:
            d2 = math.inf
        if not math.isfinite(d2):
            d2 = math.inf
        c.d2.append(min(d2, L.gate))
        full = len(c.d2) == c.d2.maxlen
        if c.mismatch:
            if full and c.nis() <= L.nis_max:
                c.mismatch, c.P_frozen = False, None
                c.d2.clear()
                self.counts["map_mismatch_cleared"] += 1
            else:
                self.counts["mismatch_refused"] += 1
                return False
        elif full and c.nis() > L.nis_max:
            if not self.mismatch:
                self.counts["map_mismatch"] += 1
            c.mismatch, c.P_frozen = True, self.ekf.P[:3, :3].copy()
            c.d2.clear()
            self.counts["mismatch_refused"] += 1
            return False
        if d2 > L.gate:
            self.counts["gate_refused"] += 1
            return False
        return True

    def scan(self, scan: Scan, stamp: float) -> None:
        """A scan taken at plant time ``stamp`` [s]: held until the odometry after it arrives."""
        if self._odom is not None and stamp < self._odom[0]:
            self.counts["scan_late"] += 1
            return
        self._held.append((stamp, scan))
        if len(self._held) > MAX_HELD:
            self._held.pop(0)
            self.counts["scan_unpaired"] += 1

    def odometry(self, pose: tuple[float, float, float], stamp: float) -> PoseEst | None:
        """An odometry sample (x, y, theta) at plant time ``stamp`` [s]: fuses the scans held before it and
        returns the estimate at this sample (None until the filter has a start)."""
        pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        if not all(math.isfinite(v) for v in pose):
            return None
        if self._odom is None or self.ekf is None:  # the first odometry is the start pose
            self.ekf = PoseEkf(pose, self.noise)
            if self._drift is not None:  # the robot's own odometry errors, learned by a filter before this one
                self.ekf.x[3:], self.ekf.P[3:, 3:] = self._drift
            self._odom = (stamp, pose)
            self._held = [(t, s) for t, s in self._held if t >= stamp]
            return self._estimate(pose) if self.localised else None
        t0, o0 = self._odom
        gap = stamp - t0
        keep: list[tuple[float, Scan]] = []
        for t, sc in self._held:
            if t > stamp:
                keep.append((t, sc))
            elif gap > self.max_gap or gap <= 0.0:
                self.counts["scan_unpaired"] += 1
            else:
                o_s = interpolate(o0, pose, (t - t0) / gap)
                self.ekf.predict(increment(o0, o_s))
                self._fuse(sc, t)
                t0, o0 = t, o_s
        self._held = keep
        self.ekf.predict(increment(o0, pose))
        self._odom = (stamp, pose)
        return self._estimate(pose) if self.localised else None

    def _globalise(self, pts: np.ndarray, stamp: float) -> None:
        """Global localisation on this scan's points (module docstring), at most once per GLOBAL_EVERY_S."""
        assert self.ekf is not None
        if stamp - self._t_global < GLOBAL_EVERY_S:
            return
        self._t_global = stamp
        g = global_match(pts, self.lmap, self.ekf.pose, *self.L.start_search)
        if g is None or not g.unique or g.inliers < GLOBAL_INLIERS:
            self.counts["global_ambiguous"] += 1
            return
        self.ekf.reset_pose(g.pose, GLOBAL_STEP)
        self.localised = True
        self.counts["global_fix"] += 1

    def _fuse(self, sc: Scan, stamp: float = 0.0) -> None:
        self.counts["scans"] += 1
        assert self.ekf is not None
        if scan_fault(sc):
            self.counts["scan_fault"] += 1
            self.counts["coast"] += 1
            return
        L = self.L
        matches: list[Match] = []
        if not self.localised and not self.lmap.empty:
            self._globalise(scan_points(sc, self.range_min), stamp)
        if not self.localised:
            self.counts["coast"] += 1
            return
        if not self.lmap.empty:
            pts = scan_points(sc, self.range_min)
            full = abs(float(sc.angle_step)) * len(sc.ranges) >= 2 * math.pi - 0.5 * abs(float(sc.angle_step))
            segs = segments(pts, L.segment_gap, L.min_points, full)
            matches = match_scan(pts, segs, self.ekf.pose, self.ekf.P[:3, :3], self.lmap, L.range_noise, L.gate,
                                 L.rms_max, float(sc.range_max), assoc=(L.assoc_m, L.assoc_rad))
        fused = []
        for m in matches:
            # re-linearised at the current estimate: earlier matches of this scan have moved it
            if m.kind == "circle":
                h, H = predict_circle(self.ekf.pose, self.lmap.circles[m.index, :2])
                nu = m.z - h
            else:
                h, H, _ = predict_wall(self.ekf.pose, self.lmap.walls[m.index])
                nu = m.z - h
                nu[1] = wrap(float(nu[1]))
            R = m.R * L.r_inflate + (self._floor_circle if m.kind == "circle" else self._floor_wall)
            if self.noise.o_pos or self.noise.o_th:
                R = R + read_noise(H, self.noise.o_pos, self.noise.o_th)
            if not self._check(m, nu, H, R):
                continue
            if self.ekf.update(nu, H, R):
                fused.append(m)
            else:
                self.counts["update_refused"] += 1
        self.last_matches = fused
        self.counts["matched"] += len(fused)
        self._seen += len(fused)
        self._ids.update(self.lmap.obstacle(m.kind, m.index) for m in fused)
        if not fused:
            self.counts["coast"] += 1

    def _estimate(self, odom: tuple[float, float, float]) -> PoseEst:
        assert self.ekf is not None
        x, y, th = (float(v) for v in self.ekf.pose)
        sd = np.sqrt(np.maximum(np.diag(self.ekf.P)[:3], 0.0))
        n, self._seen = self._seen, 0
        self.counts["estimates"] += 1
        if n == 0:
            self.counts["estimates_coast"] += 1
        ids, self._ids = np.array(sorted(self._ids)[:MAX_LANDMARKS], dtype=float), set()
        return PoseEst(x=x, y=y, theta=wrap(th), odom_x=odom[0], odom_y=odom[1], odom_theta=odom[2],
                       std_x=float(sd[0]), std_y=float(sd[1]), std_theta=float(sd[2]), landmarks=n, matched=ids)
