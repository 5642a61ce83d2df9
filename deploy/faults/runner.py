"""The fault runner: every fault of :data:`~deploy.faults.registry.FAULTS` on a live
:class:`~deploy.faults.system.System` (real processes over real Zenoh): it is injected, its safe state is checked
from ground truth and health counters (:mod:`deploy.faults.check`), it is cleared, and the system must resume.

Faults of a layout share one running system, in registry order; :func:`run_one` heals what a fault left behind
(a frozen or dead process, a cut or shaped link). ``long`` faults run only in the long variant. A layout that
cannot run here (no network namespaces) gives rows marked skipped, with the reason: never rows that hold.
``remanip fault run`` and ``tests/deploy/faults/test_fault.py`` both go through :func:`run_one`.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterable
from pathlib import Path

from common.scenario import Scenario, load
from deploy.faults import mesh, net  # noqa: F401  the catalogue: importing it registers its faults
from deploy.faults.check import Deadlines, Row, Trial, now
from deploy.faults.registry import FAULTS, LAYOUTS, Fault
from deploy.faults.system import System
from deploy.netsim import netns

__all__ = ["FAULTS", "LAYOUTS", "Fault", "heal", "matrix", "recording_row", "run_faults", "run_one", "select",
           "summary"]


def select(names: Iterable[str] | None = None, long: bool = False, layout: str | None = None) -> list[Fault]:
    """Faults by name (all if None; ``long`` ones only when asked), in registry order; KeyError names the unknown."""
    if names is not None:
        names = list(names)
        unknown = [n for n in names if n not in FAULTS]
        if unknown:
            raise KeyError(f"unknown fault(s) {unknown}; known: {list(FAULTS)}")
    return [f for f in FAULTS.values() if (names is None and (long or not f.long) or names and f.name in names)
            and (layout is None or f.layout == layout)]


def heal(S) -> None:
    """Undo what a fault may have left: thaw everything, restart what died, link up, no shaping."""
    for p in S.procs.values():
        p.signal(signal.SIGCONT)
    for name, p in S.procs.items():
        if not p.running():
            S.restart(name)
    if S.net is not None and not S.net.link_up():
        S.link(True)
    if S.relay is not None:
        S.shape(delay=0.0, jitter=0.0, loss=0.0)


def run_one(S, f: Fault, dl: Deadlines, echo: Callable[[str], None] = lambda s: None) -> Row:
    """Run fault ``f`` on the running system ``S``; never raises (a failure is a row that does not hold)."""
    T = Trial(S, f.name, f.expected, dl)
    echo(f"fault: {f.name} ...")
    try:
        T.steady()
        f.run(T)
        T.require(all(S.procs[n].running() for n in S.procs), f"process(es) died: "
                  f"{[n for n, p in S.procs.items() if not p.running()]}")
    except Exception as e:  # the row says what went wrong; the system is healed for the next fault
        T.require(False, f"{type(e).__name__}: {e}")
    try:
        T.excursion(now(), load(S.scenario).params)  # also of a row that failed: how far the gripper went
    except Exception as e:
        T.unchecked.append(f"excursion: {type(e).__name__}: {e}")
        T.excursion_text = "not checked: " + T.unchecked[-1]
    finally:
        try:
            heal(S)
        except Exception as e:
            T.require(False, f"could not heal the system: {e}")
    row = T.row()
    if f.known and not row.ok:
        row.problems.append(f"known defect: {f.known}")
    echo(f"  {'FAILS' if not row.ok else row.status}: {row.observed}; safe {row.t_safe}; recovered {row.recovered}; "
         f"excursion {row.excursion}" + ("" if row.ok else f"\n  problems: {'; '.join(row.problems)}")
         + (f"\n  not checked: {'; '.join(row.unchecked)}" if row.unchecked else ""))
    return row


def recording_row(recordings: list[Path], sc: Scenario) -> Row:
    """The whole run, judged from the telemetry recordings (.rrd): no contact anywhere."""
    from deploy.telemetry.recording import RecordingError, read_scalars

    row = Row("whole run (recording)", "no contact with an obstacle at any time, from the .rrd ground truth",
              excursion="n/a (the rows judge it)")
    r0 = sc.params.plant.base_radius
    mins, span = [], 0.0
    for rrd in recordings:
        try:
            t, v = read_scalars(rrd, "metrics/clearance")
        except RecordingError as e:
            row.problems.append(str(e))
            continue
        if len(t):
            mins.append(float(v[:, 0].min()))
            span += float(t[-1] - t[0])
    if mins:
        row.observed = f"{len(mins)} recordings, {span:.0f} s of plant time, least clearance {min(mins):.3f} m"
        if min(mins) < r0:
            row.problems.append(f"clearance {min(mins):.3f} m < base radius {r0} m: contact")
    else:
        row.problems.append("no clearance recorded")
    row.ok = not row.problems
    return row


def run_faults(faults: list[Fault], workdir: Path | None = None, scenario: Path | None = None,
               echo: Callable[[str], None] = print) -> list[Row]:
    """Run ``faults``, one system per layout (skipped, with the reason, where namespaces are unavailable)."""
    rows: list[Row] = []
    for layout in LAYOUTS:
        group = [f for f in faults if f.layout == layout]
        if not group:
            continue
        why = netns.unavailable() if layout in ("tcp", "udp") else None
        if why:
            rows += [Row(f.name, f.expected, f"skipped: {why}", ok=False, skipped=why, excursion="skipped")
                     for f in group]
            continue
        wd = Path(workdir) / layout if workdir else None
        S = System(layout, scenario=scenario, workdir=wd, echo=echo)
        sc = load(S.scenario if scenario is None else scenario)
        with S:
            for f in group:
                rows.append(run_one(S, f, Deadlines.of(sc), echo))
        if layout == "mesh" and S.recordings:
            rows.append(recording_row(S.recordings, sc))
    return rows


def matrix(rows: list[Row]) -> str:
    """The fault matrix as a Markdown table (fault, expected, observed, time to safe state, recovered, the
    gripper's excursion and its bound, holds: yes, skipped, not checked (what), or **NO** with the problems)."""
    def cell(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    out = ["| fault | expected | observed | time to safe state | recovered | gripper excursion (bound) | holds |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        holds = {"skipped": "skipped", "holds": "yes"}.get(r.status) or (
            "not checked: " + "; ".join(r.unchecked) if r.status == "not checked"
            else "**NO**: " + "; ".join(r.problems))
        out.append(f"| {cell(r.fault)} | {cell(r.expected)} | {cell(r.observed)} | {cell(r.t_safe)} | "
                   f"{cell(r.recovered)} | {cell(r.excursion)} | {cell(holds)} |")
    return "\n".join(out)


def summary(rows: list[Row]) -> str:
    """``"H hold, F fail, N not checked, S skipped"``, then the rows that fail (a known defect says so) and those
    not checked."""
    n = {k: sum(r.status == k for r in rows) for k in ("holds", "fails", "not checked", "skipped")}
    bad = [r.fault + (" (known defect)" if any(p.startswith("known defect") for p in r.problems) else "")
           for r in rows if r.status == "fails"]
    unchecked = [r.fault for r in rows if r.status == "not checked"]
    return (f"{n['holds']} hold, {n['fails']} fail, {n['not checked']} not checked, {n['skipped']} skipped"
            + (f"; NOT holding: {', '.join(bad)}" if bad else "")
            + (f"; not checked: {', '.join(unchecked)}" if unchecked else ""))
