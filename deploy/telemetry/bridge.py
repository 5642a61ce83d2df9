"""The telemetry bridge: bus -> Rerun (docs/design.md, "Telemetry (Rerun)"), the one code path of
``simulate --record``, ``run --record`` and ``remanip telemetry``.

Inputs and the fields used (common.messages, schema version 1):

==================  ==========  ========================================================================
topic               type        fields
==================  ==========  ========================================================================
plant/truth         Truth       t [s], base (x, y, theta) [m, rad], v_b [m/s], r_g [m], q [rad], clearance [m]
arm/gripper_ref     GripperRef  r_dg [m], s, C, r_g [m] (the arm's estimate), done (latest value only)
plant/scan          Scan        angle_min, angle_step [rad] (base frame), ranges [m], range_max [m]
plant/odom          Odom        x, y [m], theta [rad]
base/cmd_vel        CmdVel      vx, vy [m/s], omega [rad/s]
base/pose_est       PoseEst     x, y [m], theta [rad]: the laser-corrected pose (``state/base_est``); matched:
                                the landmarks it fused (``world/landmarks/matched``)
<node>/health       Health      node, tasks {task: late_p99, exec_p99 [s], overruns, skipped}, counters
==================  ==========  ========================================================================

Lean by construction: a message only copies its numbers into a growable row buffer; every
``flush_s`` of clock time (and at :meth:`TelemetryBridge.stop`) the rows are turned into
metrics with numpy and sent with one ``send_columns`` per entity.

Timeline ``sim_time`` [s] is plant time. Each Truth sample is one row at ``Truth.t``, *paired
with the latest GripperRef received at or before it* (sample and hold: the reference entities
``metrics/gripper_error*``, ``ref_base_*``, ``s``, ``C`` and ``state/ref`` exist from the first
paired row on); a new incarnation of the plant (its restart) drops the references queued and held
before it (counted ``gripper_ref:before_restart``). Other topics are placed on plant time as estimated
at reception, last ``Truth.t`` + (now - its reception time); before the first Truth there is no plant
time on a wall clock (stamps are the host's monotonic clock): those messages are not logged, except
on a virtual clock, whose time is plant time.

Beyond the entities of docs/design.md (:data:`ENTITIES`): the 3-D scene ``world/base`` (Transform3D, with
its static ``footprint``), the robot model (deploy.telemetry.robot: the generated URDF's link geometry, static,
under ``world/xr4000_puma560/``, posed by ``world/transforms`` at every ground-truth sample: the base pose as the
root transform, the joint transforms at the true q), ``world/gripper``,
``world/ref`` (scene_hz), ``world/laser`` (scan_hz, in the world), static ``world/path`` and
``world/obstacles/<i>`` (outline, R_L, R_U), ``world/landmarks/matched`` (with ``[localisation] landmarks``, one
row per PoseEst: the outlines of the obstacles whose landmarks the filter fused since the previous estimate,
drawn over ``world/obstacles/<i>`` in :data:`LANDMARK_COLOUR`; an empty row while it coasts; an index that names no
obstacle of the scenario is left out, counted ``pose_est:bad_landmark``), ``world/trails/{base,gripper}/<k>``;
``state/odom``,
``state/cmd_vel``, ``state/base_est`` (with ``[localisation] landmarks``); ``bounds/{distance,clearance,speed}``
(R_min R_LG R_UG R_max; R_L R_U; V_max) for the plots; ``events`` (TextLog: the reference waits / moves again,
path completed; the alarm ``map_mismatch`` raised and cleared, WARN), ``world/alarms/map_mismatch`` (a red marker
over the base's estimated position while the base's localisation distrusts the map, cleared with the alarm: from
the base's health counter ``loc_map_mismatch_active``);
and ``health/<node>/<task>`` (:data:`HEALTH_KEYS`; :data:`HIST_KEYS` for the histogram
pseudo-tasks such as the plant's ``loop_latency``) and ``health/<node>/counters/<name>``, each from its first
non-zero value on.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from common.bus import Bus
from common.clock import Clock
from common.frames import base_positions
from common.messages import CmdVel, GripperRef, Health, Odom, PoseEst, Scan, Truth
from common.node import Node
from common.scenario import Scenario
from common.topics import NODES
from deploy.telemetry import scene
from deploy.telemetry.blueprint import BASE_COLOUR, GRIPPER_COLOUR, LANDMARK_COLOUR, TIMELINE, log_static
from deploy.telemetry.recording import load_run_metadata, save_run_metadata  # noqa: F401  (re-exported)
from deploy.telemetry.robot import RobotView
from deploy.telemetry.sink import Sink, have_display, open_recording  # noqa: F401  (re-exported)

METRICS = ("metrics/gripper_error", "metrics/gripper_error_est", "metrics/ref_base_cyl", "metrics/ref_base_sph",
           "metrics/clearance", "metrics/base_speed", "metrics/s", "metrics/C")
STATE = ("state/ref", "state/gripper", "state/base")
ENTITIES = METRICS + STATE  #: the entities reports and tests rely on (docs/design.md's table)
ALARM_COLOUR = (230, 30, 30)  #: the map_mismatch marker (world/alarms/map_mismatch)
ALARM_Z = 0.8  #: [m] height of the marker above the shoulder plane (above the arm, visible from the top)
#: values of health/<node>/<task> for a task (times in ms: lateness over the run so far, execution time)
REF_QUEUE = 4096  #: [-] references kept waiting for their ground truth (about a minute at 65 Hz)
HEALTH_KEYS = ("late_p50", "late_p99", "late_max", "exec_p99", "overruns", "skipped")
HIST_KEYS = ("p50", "p99", "max")  #: values of health/<node>/<task> for a histogram pseudo-task [ms]
_MS = {"late_p50", "late_p99", "late_max", "exec_p99", "p50", "p99", "max"}  #: keys logged in ms
LANDMARK_LIFT = 0.01  #: [m] matched landmarks are drawn this far above the floor, over the obstacle's outline
LANDMARK_RADIUS = 0.015  #: [m] their line radius (the obstacle outline's is 0.006)

# column layout of the truth rows
_T, _BASE, _VB, _RG, _CLR, _HAS, _RDG, _S, _C, _RGE, _DONE, _RBE = 0, 1, 4, 6, 9, 10, 11, 14, 15, 16, 19, 20
_Q, _W = 23, 29  # q (6), row width


class _Rows:
    """Growable float64 row buffer: ``row()`` hands out the next row (a view), ``take()`` empties it."""

    __slots__ = ("a", "n")

    def __init__(self, width: int, capacity: int = 1024) -> None:
        self.a = np.zeros((capacity, width))
        self.n = 0

    def row(self) -> np.ndarray:
        if self.n == len(self.a):
            self.a = np.concatenate([self.a, np.zeros_like(self.a)])
        self.n += 1
        return self.a[self.n - 1]

    def take(self) -> np.ndarray:
        out = self.a[: self.n].copy()
        self.n = 0
        return out


@dataclass
class _Trail:
    k: int = -1  #: window index
    pts: list = field(default_factory=list)
    next_t: float = float("-inf")  #: [s] next re-log of the growing window


def _next_tick(prev: float, dt: float, t: float) -> float:
    """Next decimation deadline [s] after a sample taken at ``t``: on the grid prev + dt, or t + dt after a gap."""
    n = prev + dt
    return n if n > t else t + dt


def _scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, v: np.ndarray) -> None:
    """One send_columns of Scalars rows ``v`` (n,) or (n, k) at times ``t`` [s]."""
    if len(t) == 0:
        return
    cols = rr.Scalars.columns(scalars=np.ascontiguousarray(v, dtype=float).ravel())
    if v.ndim == 2:
        cols = cols.partition(np.full(len(t), v.shape[1]))
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=cols)


class TelemetryBridge(Node):
    """Subscribes to the bus and logs the telemetry entities and the 3-D scene to Rerun.

    ``sink``: a :class:`Sink` or a RecordingStream owned by the caller. ``flush_s`` [s] of clock
    time between sends (default 1 s on a wall clock, for about a second of viewer latency, 10 s
    on a virtual one); ``scene_hz`` [Hz]: rate of the 3-D scene; ``scan_hz`` [Hz]: laser points;
    ``trail_window_s`` [s]: trails are drawn as one entity per window so their cost stays linear.
    """

    name = "telemetry"

    def __init__(self, clock: Clock, bus: Bus, scenario: Scenario, sink: Sink | rr.RecordingStream | None = None,
                 flush_s: float | None = None, scene_hz: float = 10.0, scan_hz: float = 10.0,
                 health_nodes: tuple[str, ...] = NODES, trail_window_s: float = 10.0,
                 recording_id: str | None = None) -> None:
        super().__init__(clock, bus, health_hz=scenario.params.rates.health_hz)
        self.scenario = scenario
        self._owned = not isinstance(sink, rr.RecordingStream)
        self.rec = open_recording(sink or Sink(), scenario, recording_id) if self._owned else sink
        self.flush_s = flush_s if flush_s is not None else (10.0 if clock.virtual else 1.0)
        self.scene_dt, self.scan_dt, self.trail_window = 1.0 / scene_hz, 1.0 / scan_hz, trail_window_s
        self._truth = _Rows(_W)
        self._scene = _Rows(1 + 3 + 3 + 3 + 1)  # t, base, r_g, r_dg, has_ref
        self._odom, self._cmd, self._est = _Rows(4), _Rows(4), _Rows(4)
        self._scans: list[tuple[float, np.ndarray]] = []
        #: the obstacle outlines a matched landmark is drawn as, by scenario obstacle index
        self._outlines = [scene.on_floor(scene.outline(o, 0.0), scene.FLOOR_Z + LANDMARK_LIFT)
                          for o in scenario.obstacles]
        self._matched: list[tuple[float, list[int]]] = []  #: (t, obstacle indices) per PoseEst
        self._alarm = 0  #: the base's map_mismatch alarm as last heard (0: clear)
        self._alarms: list[tuple[float, int, float, float]] = []  #: (t, raised, x, y) changes to log
        self._est_xy = (0.0, 0.0)  #: [m] the last estimated base position (where the alarm's marker goes)
        self._health: dict[str, list[tuple[float, list[float]]]] = {}
        self._health_keys: dict[str, tuple[str, ...]] = {}  # task series -> the keys of its columns
        self._named: set[str] = set()  # health entities logged so far (from their first non-zero value)
        # references wait here until ground truth of their moment arrives (paired by plant clock, not by arrival:
        # a starved bridge receives truth and references in bursts from two streams)
        self._refs: deque[GripperRef] = deque(maxlen=REF_QUEUE)
        self._ref: GripperRef | None = None
        self._truth_t, self._truth_rx, self._pose = float("nan"), 0.0, None
        self._plant_inc: int | None = None  #: incarnation of the plant whose truth came last
        self._next_scene = self._next_scan = float("-inf")
        self._trails = {"base": _Trail(), "gripper": _Trail()}
        self._last_C: float | None = None
        self._done_logged = False
        self._closed = False
        self._listen("arm/gripper_ref", self._refs.append, name="gripper_ref")
        self._listen("plant/truth", self._on_truth)
        self._listen("plant/scan", self._on_scan)
        self._listen("plant/odom", self._on_odom)
        self._listen("base/cmd_vel", self._on_cmd)
        self._listen("base/pose_est", self._on_pose_est, name="pose_est")
        for n in health_nodes:
            self._listen(f"{n}/health", self._on_health, name=f"{n}_health")
        self.every(1.0 / self.flush_s, self.flush, name="flush", phase=self.flush_s)
        log_static(self.rec, scenario)
        self.robot = RobotView(self.rec, scenario.params.plant) if self.rec.is_enabled() else None

    def _listen(self, topic: str, fn, name: str | None = None) -> None:
        """On a wall clock, a timed handler under the node lock (transport threads vs the flush task);
        on a virtual clock (one thread, nothing to time) the bare callback, to stay lean."""
        if self.clock.virtual:
            self.bus.subscribe(topic, fn)
        else:
            self.on_message(topic, fn, name=name)

    # ---- message handlers: copy numbers, nothing else
    def _on_truth(self, m: Truth) -> None:  # type: ignore[override]
        row = self._truth.row()
        row[_T] = m.t
        row[_BASE:_VB] = m.base
        row[_VB:_RG] = m.v_b
        row[_RG:_CLR] = m.r_g
        row[_CLR] = m.clearance
        row[_Q:_W] = m.q
        if m.inc != self._plant_inc:  # a (re)started plant: references of its predecessor never pair with it
            if self._plant_inc is not None and self._refs:
                self.count("gripper_ref:before_restart", len(self._refs))
                self._refs.clear()
                self._ref = None
            self._plant_inc = m.inc
        ref = self._ref_at(m.stamp)
        if ref is not None:
            row[_HAS] = 1.0
            row[_RDG:_S] = ref.r_dg
            row[_S] = ref.s
            row[_C] = ref.C
            row[_RGE:_DONE] = ref.r_g
            row[_DONE] = ref.done
            row[_RBE:_Q] = ref.r_b
        else:
            row[_HAS] = 0.0
        self._truth_t, self._truth_rx, self._pose = m.t, self.clock.now(), m.base
        if m.t >= self._next_scene:
            self._next_scene = _next_tick(self._next_scene, self.scene_dt, m.t)
            s = self._scene.row()
            s[0], s[1:4], s[4:7] = m.t, m.base, m.r_g
            if ref is not None:
                s[7:10], s[10] = ref.r_dg, 1.0
            else:
                s[10] = 0.0

    def _ref_at(self, stamp: float) -> GripperRef | None:
        """The newest reference computed from a joint state no later than the truth stamp ``stamp`` (plant clock)."""
        q = self._refs
        while q and q[0].t_plant <= stamp:
            self._ref = q.popleft()
        return self._ref

    def plant_time(self, stamp: float) -> float | None:
        """Plant time [s] now: last Truth.t + time since it arrived. Before the first Truth: ``stamp`` on a
        virtual clock (simulated time is plant time), None on a wall clock (unknown: not logged)."""
        if self._pose is None:
            return stamp if self.clock.virtual else None
        return self._truth_t + (self.clock.now() - self._truth_rx)

    def _on_scan(self, m: Scan) -> None:  # type: ignore[override]
        t = self.plant_time(m.stamp)
        if t is None or self._pose is None or t < self._next_scan:
            return
        self._next_scan = _next_tick(self._next_scan, self.scan_dt, t)
        self._scans.append((t, scene.scan_points(m.angle_min, m.angle_step, m.ranges, m.range_max, self._pose)))

    def _on_odom(self, m: Odom) -> None:  # type: ignore[override]
        t = self.plant_time(m.stamp)
        if t is not None:
            row = self._odom.row()
            row[0], row[1], row[2], row[3] = t, m.x, m.y, m.theta

    def _on_pose_est(self, m: PoseEst) -> None:  # type: ignore[override]
        t = self.plant_time(m.stamp)
        if t is None:
            return
        row = self._est.row()
        row[0], row[1], row[2], row[3] = t, m.x, m.y, m.theta
        self._est_xy = (float(m.x), float(m.y))
        n = len(self._outlines)
        ids = [int(i) for i in m.matched if i == int(i) and 0 <= i < n]
        if len(ids) != len(m.matched):
            self.count("pose_est:bad_landmark")
        self._matched.append((t, ids))

    def _on_cmd(self, m: CmdVel) -> None:  # type: ignore[override]
        t = self.plant_time(m.stamp)
        if t is not None:
            row = self._cmd.row()
            row[0], row[1], row[2], row[3] = t, m.vx, m.vy, m.omega

    def _on_health(self, m: Health) -> None:  # type: ignore[override]
        t = self.plant_time(m.stamp)
        if t is None:
            return
        for task, st in m.tasks.items():
            if isinstance(st, dict):
                keys = HIST_KEYS if "hist" in st else HEALTH_KEYS
                vals = [float(st.get(k, 0.0)) * (1e3 if k in _MS else 1.0) for k in keys]
                path = f"health/{m.node}/{task}"
                self._health.setdefault(path, []).append((t, vals))
                self._health_keys.setdefault(path, keys)
        a = m.counters.get("loc_map_mismatch_active") if m.node == "base" else None
        if isinstance(a, int) and not isinstance(a, bool) and int(a != 0) != self._alarm:
            self._alarm = int(a != 0)
            self._alarms.append((t, self._alarm, *self._est_xy))
        for name, v in m.counters.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                key = f"health/{m.node}/counters/{name.replace('/', '.').replace(':', '.')}"
                self._health.setdefault(key, []).append((t, [float(v)]))

    # ---- logging
    def flush(self, final: bool = False) -> None:
        """Send everything buffered since the last flush (a periodic task; also run by :meth:`stop`)."""
        if self._closed:
            return
        rows = self._truth.take()
        if len(rows):
            self._send_truth(rows)
        self._send_scene(self._scene.take(), final)
        o = self._odom.take()
        _scalars(self.rec, "state/odom", o[:, 0], o[:, 1:])
        e = self._est.take()
        if len(e):
            _scalars(self.rec, "state/base_est", e[:, 0], e[:, 1:])
        c = self._cmd.take()
        _scalars(self.rec, "state/cmd_vel", c[:, 0], c[:, 1:])
        if self._scans:
            t = np.array([s[0] for s in self._scans])
            pts = np.vstack([s[1] for s in self._scans])
            cols = rr.Points3D.columns(positions=pts).partition([len(s[1]) for s in self._scans])
            self.rec.send_columns("world/laser", indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=cols)
            self._scans = []
        if self._matched:
            self._send_landmarks(self._matched)
            self._matched = []
        for ta, raised, x, y in self._alarms:
            self.rec.set_time(TIMELINE, duration=ta)
            if raised:
                self.rec.log("world/alarms/map_mismatch", rr.Points3D([[x, y, ALARM_Z]], colors=[ALARM_COLOUR],
                                                                      radii=0.06, labels=["map_mismatch"]))
                self.rec.log("events", rr.TextLog("map_mismatch: the laser disagrees with the map; on odometry",
                                                  level="WARN"))
            else:
                self.rec.log("world/alarms/map_mismatch", rr.Clear(recursive=False))
                self.rec.log("events", rr.TextLog("map_mismatch cleared: the landmarks agree again", level="INFO"))
        self._alarms = []
        for path, vals in self._health.items():
            if path not in self._named:  # a health series starts at its first non-zero value: quiet costs nothing
                first = next((i for i, v in enumerate(vals) if any(v[1])), None)
                if first is None:
                    continue
                vals = vals[first:]
                self._named.add(path)
                keys = self._health_keys.get(path)
                names = [f"{k} [ms]" if k in _MS else k for k in keys] if keys else [path.rsplit("/", 1)[-1]]
                self.rec.log(path, rr.SeriesLines(names=names), static=True)
            if vals:
                _scalars(self.rec, path, np.array([v[0] for v in vals]), np.array([v[1] for v in vals]))
        self._health = {k: [] for k in self._health}

    def _send_landmarks(self, rows: list[tuple[float, list[int]]]) -> None:
        """``world/landmarks/matched``: one row of obstacle outlines per estimate, in one send_columns."""
        strips = [self._outlines[i] for _, ids in rows for i in ids]
        k = len(strips)
        cols = rr.LineStrips3D.columns(strips=strips, colors=np.tile(LANDMARK_COLOUR, (k, 1)).reshape(k, 3),
                                       radii=np.full(k, LANDMARK_RADIUS),
                                       labels=[f"landmark: obstacle {i}" for _, ids in rows for i in ids])
        idx = [rr.TimeColumn(TIMELINE, duration=[r[0] for r in rows])]
        self.rec.send_columns("world/landmarks/matched", indexes=idx,
                              columns=cols.partition([len(ids) for _, ids in rows]))

    def _send_truth(self, rows: np.ndarray) -> None:
        rec, sc = self.rec, self.scenario
        P = sc.params.paper
        t = rows[:, _T]
        _scalars(rec, "metrics/clearance", t, rows[:, _CLR])
        _scalars(rec, "metrics/base_speed", t, np.hypot(rows[:, _VB], rows[:, _VB + 1]))
        _scalars(rec, "state/gripper", t, rows[:, _RG:_CLR])
        _scalars(rec, "state/base", t, rows[:, _BASE:_VB])
        if self.robot is not None:  # the robot model at every ground-truth sample (Rates.truth_hz)
            self.robot.send([rr.TimeColumn(TIMELINE, duration=t)], rows[:, _BASE:_VB], rows[:, _Q:_W])
        ends = t[[0, -1]]
        _scalars(rec, "bounds/distance", ends, np.tile([P.R_min, P.R_LG, P.R_UG, P.R_max], (2, 1)))
        _scalars(rec, "bounds/clearance", ends, np.tile([P.R_L, P.R_U], (2, 1)))
        _scalars(rec, "bounds/speed", ends, np.full(2, P.V_max))
        p = rows[rows[:, _HAS] > 0]
        if not len(p):
            return
        tp, r_dg = p[:, _T], p[:, _RDG:_S]
        cyl, sph = scene.ref_base_distances(r_dg, base_positions(p[:, _BASE:_VB], sc.params.plant.mount_xy))
        _scalars(rec, "metrics/gripper_error", tp, np.linalg.norm(r_dg - p[:, _RG:_CLR], axis=1))
        _scalars(rec, "metrics/gripper_error_est", tp, np.linalg.norm(r_dg - p[:, _RGE:_DONE], axis=1))
        _scalars(rec, "metrics/ref_base_cyl", tp, cyl)
        _scalars(rec, "metrics/ref_base_sph", tp, sph)
        # the same distances as the arm and the base see them: r_dg - r_b with r_b from odometry (GripperRef.r_b)
        cyl_e, sph_e = scene.ref_base_distances(r_dg, p[:, _RBE:_Q])
        _scalars(rec, "metrics/ref_base_cyl_est", tp, cyl_e)
        _scalars(rec, "metrics/ref_base_sph_est", tp, sph_e)
        _scalars(rec, "metrics/s", tp, p[:, _S])
        _scalars(rec, "metrics/C", tp, p[:, _C])
        _scalars(rec, "state/ref", tp, r_dg)
        self._log_events(tp, p[:, _C], p[:, _DONE])

    def _log_events(self, t: np.ndarray, C: np.ndarray, done: np.ndarray) -> None:
        """Text events: the reference stops (C = 0) or moves again, and the path is completed."""
        prev = np.concatenate([[C[0] if self._last_C is None else self._last_C], C[:-1]])
        events = [(float(t[i]), "reference waits (C = 0)" if C[i] == 0 else "reference moves again (C > 0)")
                  for i in np.flatnonzero((C == 0) != (prev == 0))]
        if not self._done_logged and done.any():
            events.append((float(t[np.argmax(done > 0)]), "path completed (s = 1)"))
            self._done_logged = True
        for ti, text in sorted(events):
            self.rec.set_time(TIMELINE, duration=ti)
            self.rec.log("events", rr.TextLog(text, level="INFO"))
        self._last_C = float(C[-1])

    def _send_scene(self, s: np.ndarray, final: bool = False) -> None:
        if not len(s):
            return
        rec = self.rec
        t, base, r_g = s[:, 0], s[:, 1:4], s[:, 4:7]
        n, idx = len(t), [rr.TimeColumn(TIMELINE, duration=t)]
        half = 0.5 * base[:, 2]
        zero = np.zeros(n)
        rec.send_columns("world/base", indexes=idx, columns=rr.Transform3D.columns(
            translation=np.column_stack([base[:, :2], zero]),
            quaternion=np.column_stack([zero, zero, np.sin(half), np.cos(half)])))  # (x, y, z, w) about z
        rec.send_columns("world/gripper", indexes=idx, columns=rr.Points3D.columns(positions=r_g))
        has = s[:, 10] > 0
        if has.any():
            rec.send_columns("world/ref", indexes=[rr.TimeColumn(TIMELINE, duration=t[has])],
                             columns=rr.Points3D.columns(positions=s[has, 7:10]))
        self._grow_trail("base", t, scene.on_floor(base[:, :2]), final)
        self._grow_trail("gripper", t, r_g, final)

    def _grow_trail(self, name: str, t: np.ndarray, pts: np.ndarray, final: bool = False) -> None:
        """Trails: one LineStrips3D entity ``world/trails/<name>/<k>`` per ``trail_window_s``, re-logged every
        second of plant time while it grows (one send per window per flush), so a whole run costs O(n)."""
        tr = self._trails[name]
        out: dict[int, list[tuple[float, np.ndarray]]] = {}
        for ti, p in zip(t.tolist(), pts):
            k = int(ti // self.trail_window)
            if k != tr.k:
                if len(tr.pts) > 1:
                    tr.pts.append(p)
                    out.setdefault(tr.k, []).append((ti, np.array(tr.pts)))
                tr.k, tr.pts, tr.next_t = k, [p], ti
            else:
                tr.pts.append(p)
            if ti >= tr.next_t and len(tr.pts) > 1:
                out.setdefault(k, []).append((ti, np.array(tr.pts)))
                tr.next_t = ti + 1.0
        if final and len(tr.pts) > 1 and len(t):
            out.setdefault(tr.k, []).append((float(t[-1]), np.array(tr.pts)))
        colour = BASE_COLOUR if name == "base" else GRIPPER_COLOUR
        for k, rows in out.items():
            m = len(rows)
            cols = rr.LineStrips3D.columns(strips=[r[1] for r in rows], colors=np.tile(colour, (m, 1)),
                                           radii=np.full(m, 0.005)).partition(np.ones(m, dtype=int))
            self.rec.send_columns(f"world/trails/{name}/{k:04d}",
                                  indexes=[rr.TimeColumn(TIMELINE, duration=[r[0] for r in rows])], columns=cols)

    def stop(self) -> None:
        """Flush what is buffered; close the recording if this bridge opened it (idempotent)."""
        with self.lock:
            if self._closed:
                return
            self.flush(final=True)
            self._closed = True
            self.rec.flush()
            if self._owned:
                self.rec.disconnect()
