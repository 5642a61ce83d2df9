"""A short human table of a run's summary, for the end of ``simulate`` and ``run`` (``compare`` prints its own,
deploy/compare.py).

Each figure once, named in words, at the precision of its unit (:data:`PRECISION`: what the docs quote, 111.46 s
for a time on the run's clock, 21.9 mm, 0.397 m); the full JSON stays in ``summary.json`` (``--json`` prints it).
A value the summary does not have is shown as "-". :func:`outcome` is the run's first line (completion, the run's
end, its wall time), so the table leaves those out.
"""

from __future__ import annotations

from collections.abc import Mapping

#: [decimals] a figure's precision by its unit ("s": a duration; an instant on the run's clock is :func:`instant`)
PRECISION = {"s": 1, "ms": 2, "mm": 1, "m": 3, "m/s": 3, "rad": 3, "rad/s": 3, "Hz": 2, "x": 1, "-": 3, "": 0}
INSTANT_DECIMALS = 2  #: [decimals] of a time on the run's clock (t = 111.46 s)
ROW_DECIMALS = {"error_peak_amplitude": 2}  #: key -> [decimals] where a row needs more (0.93 mm)

#: (label, summary key, unit, scale): the rows of the run table, in order
RUN_ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("true gripper error, max", "gripper_error_max", "mm", 1e3),
    ("true gripper error, RMS", "gripper_error_rms", "mm", 1e3),
    ("true gripper error, final", "gripper_error_final", "mm", 1e3),
    ("arm's estimate of it, RMS", "gripper_error_est_rms", "mm", 1e3),
    ("spectrum of the true error: largest peak", "error_peak_hz", "Hz", 1.0),
    ("  its amplitude", "error_peak_amplitude", "mm", 1e3),
    ("clearance to the obstacles, min", "clearance_min", "m", 1.0),
    ("entries into R_L (inner circle)", "R_L_entries", "", 1.0),
    ("base speed, max", "base_speed_max", "m/s", 1.0),
    ("reference-base distance in xy, min", "ref_base_cyl_min", "m", 1.0),
    ("reference-base distance in 3-D, max", "ref_base_sph_max", "m", 1.0),
    ("time in the dead zone", "dead_zone_s", "s", 1.0),
    ("time with C = 0 (reference waits)", "C_zero_s", "s", 1.0),
)


def fmt(v: object, unit: str, decimals: int | None = None) -> str:
    """A number at the precision of ``unit`` (:data:`PRECISION`) or to ``decimals``; integers as they are, None as
    "-"."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{PRECISION.get(unit, 3) if decimals is None else decimals}f}"
    return str(v)


def instant(t: float | None) -> str:
    """A time on the run's clock [s], as "t = 111.46 s"."""
    return "t = -" if t is None else f"t = {t:.{INSTANT_DECIMALS}f} s"


def outcome(summary: Mapping[str, object], t_end: float | None = None, wall_s: float | None = None,
            note: str = "") -> str:
    """The run's first line: scenario and seed, the path completed (when) or not (how far), the run's end on its
    clock (``t_end`` [s], after the settle), its wall time ``wall_s`` [s] and their ratio; ``note`` appended."""
    head = f"{summary.get('scenario', '?')} (seed {summary.get('seed', '?')}): "
    if summary.get("completed"):
        head += "path completed" + (f" at {instant(summary['t_completed'])}" if summary.get("t_completed") is not None
                                    else "")
    else:
        s = summary.get("s_final")
        head += "path NOT completed" + (f" (s reached {s:.3f} of 1)" if isinstance(s, float) else "")
    parts = [head]
    if t_end is not None:
        parts.append(f"the run ended at {instant(t_end)}")
    if wall_s is not None:
        rt = f", {t_end / wall_s:.1f}x real time" if t_end is not None and wall_s > 0 else ""
        parts.append(f"{wall_s:.1f} s of wall time{rt}")
    return "; ".join(parts) + (f"; {note}" if note else "")


def _rows(rows: list[tuple[str, str, str]]) -> str:
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"  {label:<{w}}  {value:>8} {unit}".rstrip() for label, value, unit in rows)


def run_table(summary: Mapping[str, object]) -> str:
    """The run's main figures (see :data:`RUN_ROWS`), one a line; :func:`outcome` is the line above them."""
    rows = [(label, fmt(None if summary.get(key) is None else _scaled(summary[key], scale), unit,
                        ROW_DECIMALS.get(key)), unit)
            for label, key, unit, scale in RUN_ROWS]
    return _rows(rows)


def _scaled(v: object, scale: float) -> object:
    return v * scale if isinstance(v, float) or (isinstance(v, int) and scale != 1.0) else v


def progress_line(progress, peak: bool = True) -> str:
    """The progress check of a run (a :class:`deploy.report.progress.Progress`) in words with units; ``peak``: with the
    peak true gripper error (leave it out where the table's "gripper error, max" says it)."""
    passed, detail = progress.verdict()
    if passed is None:
        return f"progress check: not checked ({detail.removeprefix('not checked: ')})"
    mm = 1e3 * progress.e_max_m
    parts = [f"longest wait of the reference (under {100 * progress.ds_min_m:g} cm of path): "
             f"{progress.longest_stall_s:.1f} s (at most {progress.stall_max_s:g} s)",
             f"longest spell of true gripper error above {mm:g} mm: {progress.longest_error_s:.1f} s "
             f"(at most {progress.e_max_s:g} s)"]
    if progress.repeat:
        parts.insert(0, f"laps of the path: {progress.laps}")
    if peak:
        parts.append(f"peak true gripper error: {1e3 * progress.e_peak:.1f} mm")
    return f"progress check: {'PASS' if passed else 'FAIL'}: " + "; ".join(parts)
