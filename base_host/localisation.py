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

Counters (``counts``): ``scans`` fused or coasted, ``coast`` scans without a landmark, ``estimates`` published,
``estimates_coast`` those with no landmark fused since the previous one (the filter coasted over that odometry
period: scans without a landmark, or no scan at all, a silent laser), ``matched`` landmark measurements fused,
``update_refused`` measurements the filter refused (singular or non-finite), ``scan_late`` scans older than the
last odometry sample, ``scan_unpaired`` scans dropped for want of odometry
(held more than ``MAX_HELD`` or across an odometry gap longer than ``max_gap``), ``scan_fault`` malformed scans.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from base_host.ekf import EkfNoise, PoseEkf, increment
from base_host.landmarks import (
    Map,
    Match,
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


def interpolate(a: tuple[float, float, float], b: tuple[float, float, float], f: float) -> tuple[float, float, float]:
    """The pose a fraction ``f`` in [0, 1] of the way from ``a`` to ``b`` (heading along the shorter turn)."""
    return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * wrap(b[2] - a[2]))


class Localiser:
    """Scans and odometry -> the filtered pose (module docstring). ``lmap``: the landmark map."""

    def __init__(self, lmap: Map, L: LocalisationParams, range_min: float, max_gap: float) -> None:
        self.lmap, self.L, self.range_min, self.max_gap = lmap, L, range_min, max_gap
        self.ekf: PoseEkf | None = None
        self.noise = EkfNoise()
        self.counts: Counter[str] = Counter()
        self._odom: tuple[float, tuple[float, float, float]] | None = None  #: (stamp, pose) of the last sample
        self._held: list[tuple[float, Scan]] = []
        self._seen = 0  #: landmarks fused since the last estimate
        self._ids: set[int] = set()  #: scenario obstacle indices of those landmarks
        self.last_matches: list[Match] = []  #: the landmarks of the last fused scan (telemetry, tests)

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
            self._odom = (stamp, pose)
            self._held = [(t, s) for t, s in self._held if t >= stamp]
            return self._estimate(pose)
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
                self._fuse(sc)
                t0, o0 = t, o_s
        self._held = keep
        self.ekf.predict(increment(o0, pose))
        self._odom = (stamp, pose)
        return self._estimate(pose)

    def _fuse(self, sc: Scan) -> None:
        self.counts["scans"] += 1
        assert self.ekf is not None
        if scan_fault(sc):
            self.counts["scan_fault"] += 1
            self.counts["coast"] += 1
            return
        L = self.L
        matches: list[Match] = []
        if not self.lmap.empty:
            pts = scan_points(sc, self.range_min)
            full = abs(float(sc.angle_step)) * len(sc.ranges) >= 2 * math.pi - 0.5 * abs(float(sc.angle_step))
            segs = segments(pts, L.segment_gap, L.min_points, full)
            matches = match_scan(pts, segs, self.ekf.pose, self.ekf.P[:3, :3], self.lmap, L.range_noise, L.gate,
                                 L.rms_max, float(sc.range_max))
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
            if self.ekf.update(nu, H, m.R * L.r_inflate):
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
