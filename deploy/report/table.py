"""A short human table of a run's summary, for the end of ``simulate`` and ``run`` (``compare`` prints its own,
deploy/compare.py).

Values to 3 significant figures with their units; the full JSON stays in ``summary.json``
(``--json`` prints it). A value the summary does not have is shown as "-".
"""

from __future__ import annotations

from collections.abc import Mapping

#: (label, summary key, unit, scale): the rows of the run table, in order
RUN_ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("simulated / plant time", "duration_s", "s", 1.0),
    ("wall time", "wall_s", "s", 1.0),
    ("real-time factor", "real_time_factor", "x", 1.0),
    ("gripper error, max", "gripper_error_max", "mm", 1e3),
    ("gripper error, RMS", "gripper_error_rms", "mm", 1e3),
    ("gripper error, final", "gripper_error_final", "mm", 1e3),
    ("arm's estimate of it, RMS", "gripper_error_est_rms", "mm", 1e3),
    ("error spectrum: largest peak", "error_peak_hz", "Hz", 1.0),
    ("  its amplitude", "error_peak_amplitude", "mm", 1e3),
    ("clearance, min", "clearance_min", "m", 1.0),
    ("entries into R_L", "R_L_entries", "", 1.0),
    ("base speed, max", "base_speed_max", "m/s", 1.0),
    ("cylindrical ||r~_dgb||, min", "ref_base_cyl_min", "m", 1.0),
    ("spherical ||r_dgb||, max", "ref_base_sph_max", "m", 1.0),
    ("time in the dead zone", "dead_zone_s", "s", 1.0),
    ("time with C = 0 (reference waits)", "C_zero_s", "s", 1.0),
)


def sig3(v: object) -> str:
    """A number to 3 significant figures (integers as they are); anything else as text, None as "-"."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _rows(rows: list[tuple[str, str, str]]) -> str:
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"  {label:<{w}}  {value:>8} {unit}".rstrip() for label, value, unit in rows)


def run_table(summary: Mapping[str, object]) -> str:
    """The run's outcome line and its main figures (see :data:`RUN_ROWS`)."""
    if summary.get("completed"):
        head = f"path completed at t = {sig3(summary.get('t_completed'))} s"
    else:
        head = f"path NOT completed: s reached {sig3(summary.get('s_final'))}"
    rows = [(label, sig3(None if summary.get(key) is None else _scaled(summary[key], scale)), unit)
            for label, key, unit, scale in RUN_ROWS]
    return f"{summary.get('scenario', '?')} (seed {summary.get('seed', '?')}): {head}\n" + _rows(rows)


def _scaled(v: object, scale: float) -> object:
    return v * scale if isinstance(v, float) or (isinstance(v, int) and scale != 1.0) else v
