"""Headline figures of a run (``summary.json``), computed from the recorded entities.

Input is what :func:`deploy.telemetry.recording.read_all` returns, ``{entity: (t [s], values (n, k))}``,
so a summary says what the recording says. Durations are time-weighted: each sample stands for
the interval to the next one (the last for the median interval).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from common.scenario import Scenario

Data = dict[str, tuple[np.ndarray, np.ndarray]]

S_DONE = 1.0 - 1e-9  #: [-] s at or above this is the end of the path
STILL_SPEED = 1e-3  #: [m/s] the base stands still below this speed
F_MIN = 0.5  #: [Hz] spectral peaks below this are drift, not ripple
LINE_PROMINENCE = 5.0  #: [-] a spectral line stands this many times above the median of its +-0.5 Hz neighbourhood
SETTLED_S = 5.0  #: [s] "from 5 s": the gripper error after the start (an unknown start's transient left out)
WITHIN_M = 0.005  #: [m] "the estimate within 5 mm of the truth" (t_pose_est_within_5mm)


def spectrum(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum of the signal ``e`` sampled at times ``t`` [s].

    The samples are put on a uniform grid at their mean interval (linear interpolation, unless
    they are uniform already), the least-squares line is removed, a Hann window is
    applied, and :math:`A(f) = 2 |X(f)| / \\sum w` so a sine of amplitude a shows as a.
    Returns (f [Hz], A [unit of e]).
    """
    t, e = np.asarray(t, dtype=float), np.asarray(e, dtype=float).ravel()
    if len(t) < 8:
        return np.zeros(0), np.zeros(0)
    n = len(t)
    dt = float(t[-1] - t[0]) / (n - 1)  # the mean interval: a plant stamping on its 1 kHz ticks jitters by 1 ms
    if np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-9):  # uniform already (to the 1 ns of a recording)
        tu, eu = t, e
    else:
        tu = t[0] + dt * np.arange(n)
        eu = np.interp(tu, t, e)
    eu = eu - np.polyval(np.polyfit(tu - tu[0], eu, 1), tu - tu[0])
    w = np.hanning(n)
    return np.fft.rfftfreq(n, dt), 2.0 * np.abs(np.fft.rfft(eu * w)) / w.sum()


def spectral_peak(t: np.ndarray, e: np.ndarray, f_min: float = F_MIN,
                  f_max: float = math.inf) -> tuple[float | None, float | None]:
    """(frequency [Hz], amplitude) of the largest local maximum of :func:`spectrum` in [f_min, f_max]."""
    f, a = spectrum(t, e)
    band = np.flatnonzero((f >= f_min) & (f <= f_max))
    if len(band) < 3:
        return None, None
    i = band[1:-1]
    peaks = i[(a[i] >= a[i - 1]) & (a[i] >= a[i + 1])]
    k = int(peaks[np.argmax(a[peaks])]) if len(peaks) else int(band[np.argmax(a[band])])
    return float(f[k]), float(a[k])


def spectral_line(t: np.ndarray, e: np.ndarray, f_min: float = F_MIN, half_width: float = 0.5,
                  min_prominence: float = LINE_PROMINENCE) -> tuple[float | None, float | None]:
    """(frequency [Hz], prominence) of the largest spectral *line* at f >= ``f_min``, or (None, None).

    A line is a local maximum of :func:`spectrum` whose prominence
    :math:`A(f) / \\mathrm{median}_{|f' - f| \\le h} A(f')` (``h = half_width`` [Hz]) is at least
    ``min_prominence``; of those, the one of largest amplitude. A periodic ripple (the odometry
    steps and their harmonics) stands out of its neighbourhood; a slow broadband wander is large
    but is no line.
    """
    f, a = spectrum(t, e)
    if len(f) < 8:
        return None, None
    h = max(1, int(round(half_width / (f[1] - f[0]))))
    background = np.median(np.lib.stride_tricks.sliding_window_view(np.pad(a, h, mode="edge"), 2 * h + 1), axis=1)
    ratio = a / np.maximum(background, 1e-300)
    i = np.arange(1, len(a) - 1)
    lines = i[(a[i] >= a[i - 1]) & (a[i] >= a[i + 1]) & (f[i] >= f_min) & (ratio[i] >= min_prominence)]
    if not len(lines):
        return None, None
    k = int(lines[np.argmax(a[lines])])
    return float(f[k]), float(ratio[k])


def weights(t: np.ndarray) -> np.ndarray:
    """Interval [s] each sample stands for: to the next sample, the last one the median interval."""
    if len(t) < 2:
        return np.zeros(len(t))
    d = np.diff(t)
    return np.append(d, np.median(d))


def _series(data: Data, entity: str) -> tuple[np.ndarray, np.ndarray] | None:
    got = data.get(entity)
    if got is None or len(got[0]) == 0:
        return None
    return got[0], got[1][:, 0]


def _f(x: Any) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def pose_error(data: Data, entity: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t [s], e [m]): the planar distance :math:`e = \\|(x, y) - (x, y)_{true}\\|` of the pose entity ``entity``
    (``state/odom``, ``state/base_est``) from the true base ``state/base``, interpolated at the entity's own times
    (those within the truth's span); None when either is missing."""
    got, truth = data.get(entity), data.get("state/base")
    if got is None or truth is None or len(got[0]) == 0 or len(truth[0]) < 2:
        return None
    t, v = got
    tb, b = truth
    keep = (t >= tb[0]) & (t <= tb[-1])
    if not keep.any():
        return None
    t, v = t[keep], v[keep]
    return t, np.hypot(v[:, 0] - np.interp(t, tb, b[:, 0]), v[:, 1] - np.interp(t, tb, b[:, 1]))


def t_within(pe: tuple[np.ndarray, np.ndarray] | None, t0: float, bound: float) -> float | None:
    """[s] the first time, from ``t0`` [s] (the truth's first sample), that a pose error series ``pe`` (t, e [m]:
    :func:`pose_error`) comes within ``bound`` [m]; None when it never does or there is none (no estimate
    published)."""
    if pe is None:
        return None
    ok = np.flatnonzero(pe[1] <= bound)
    return float(pe[0][ok[0]] - t0) if len(ok) else None


#: the base's health gauge of the localisation's map_mismatch alarm (base_host.node, 1 Hz)
MISMATCH_ENTITY = "health/base/counters/loc_map_mismatch_active"


def map_mismatch_s(data: Data, scenario: Scenario) -> float | None:
    """[s] how long the base's localisation raised ``map_mismatch`` (the laser disagreeing with the map), from its
    1 Hz health gauge, time-weighted; 0.0 when it never did; None without ``[localisation] landmarks`` (not checked).
    The gauge is recorded from its first raise on, so a run without one has no such entity."""
    if not scenario.params.localisation.landmarks:
        return None
    got = _series(data, MISMATCH_ENTITY)
    if got is None:
        return 0.0
    return float(weights(got[0])[got[1] > 0].sum())


def summarise(data: Data, scenario: Scenario, wall_seconds: float) -> dict[str, Any]:
    """Headline figures of a run; a figure whose entity is missing from ``data`` is None."""
    P = scenario.params.paper
    out: dict[str, Any] = {"scenario": scenario.name, "seed": scenario.seed}
    clr = _series(data, "metrics/clearance")
    t_run = clr[0] if clr else next((v[0] for k, v in data.items() if k.startswith("metrics/") and len(v[0])), None)
    duration = float(t_run[-1] - t_run[0]) if t_run is not None and len(t_run) > 1 else 0.0
    out["duration_s"] = duration
    out["samples"] = 0 if t_run is None else len(t_run)
    out["wall_s"] = float(wall_seconds)
    out["real_time_factor"] = duration / wall_seconds if wall_seconds > 0 else None

    s = _series(data, "metrics/s")
    done = np.flatnonzero(s[1] >= S_DONE) if s else np.zeros(0, dtype=int)
    out["completed"] = bool(len(done))
    out["t_completed"] = float(s[0][done[0]]) if len(done) else None
    out["s_final"] = float(s[1][-1]) if s else None

    err = _series(data, "metrics/gripper_error")
    if err:
        out["gripper_error_max"] = float(err[1].max())
        out["gripper_error_rms"] = float(np.sqrt(np.mean(err[1] ** 2)))
        out["gripper_error_final"] = float(err[1][-1])
        out["error_peak_hz"], out["error_peak_amplitude"] = spectral_peak(*err)
        out["error_line_hz"], out["error_line_prominence"] = spectral_line(*err)
        odom = scenario.params.rates.odom_hz
        out["error_odom_peak_hz"], out["error_odom_amplitude"] = spectral_peak(*err, odom - 0.5, odom + 0.5)
        late = err[0] >= err[0][0] + SETTLED_S
        out["gripper_error_max_from_5s"] = float(err[1][late].max()) if late.any() else None
        out["gripper_error_rms_from_5s"] = float(np.sqrt(np.mean(err[1][late] ** 2))) if late.any() else None
    else:
        out.update(gripper_error_max=None, gripper_error_rms=None, gripper_error_final=None, error_peak_hz=None,
                   error_peak_amplitude=None, error_line_hz=None, error_line_prominence=None,
                   error_odom_peak_hz=None, error_odom_amplitude=None, gripper_error_max_from_5s=None,
                   gripper_error_rms_from_5s=None)
    est = _series(data, "metrics/gripper_error_est")
    out["gripper_error_est_max"] = float(est[1].max()) if est else None
    out["gripper_error_est_rms"] = float(np.sqrt(np.mean(est[1] ** 2))) if est else None

    if clr:
        c = clr[1]
        out["clearance_min"] = _f(c.min())
        inside = c < P.R_L
        out["R_L_entries"] = int(np.count_nonzero(inside[1:] & ~inside[:-1]))  # from outside R_L to inside
    else:
        out["clearance_min"], out["R_L_entries"] = None, None

    speed = _series(data, "metrics/base_speed")
    still = None
    if speed:
        w = weights(speed[0])
        still = speed[1] < STILL_SPEED
        out["still_s"] = float(w[still].sum())
        out["base_speed_max"] = float(speed[1].max())
    else:
        out["still_s"], out["base_speed_max"] = None, None

    cyl, sph = _series(data, "metrics/ref_base_cyl"), _series(data, "metrics/ref_base_sph")
    for name, ser in (("ref_base_cyl", cyl), ("ref_base_sph", sph)):
        out[f"{name}_min"] = float(ser[1].min()) if ser else None
        out[f"{name}_max"] = float(ser[1].max()) if ser else None
    if cyl and sph and len(cyl[0]) == len(sph[0]):
        w = weights(cyl[0])
        dead = (cyl[1] > P.R_LG) & (sph[1] < P.R_UG)
        out["dead_zone_s"] = float(w[dead].sum())
        if speed is not None and still is not None:
            still_at = np.interp(cyl[0], speed[0], still.astype(float)) > 0.5
            out["dead_zone_still_s"] = float(w[dead & still_at].sum())
        else:
            out["dead_zone_still_s"] = None
    else:
        out["dead_zone_s"], out["dead_zone_still_s"] = None, None

    # the raw odometry and the laser-corrected pose against the truth
    for name, entity in (("odom", "state/odom"), ("pose_est", "state/base_est")):
        pe = pose_error(data, entity)
        e = pe[1] if pe is not None else None
        out[f"{name}_error_rms"] = float(np.sqrt(np.mean(e**2))) if e is not None else None
        out[f"{name}_error_max"] = float(e.max()) if e is not None else None
        out[f"{name}_error_final"] = float(e[-1]) if e is not None else None
        if name == "pose_est":  # its series once, for the time it comes within 5 mm too
            t0 = float(data["state/base"][0][0]) if pe is not None else 0.0
            out["t_pose_est_within_5mm"] = t_within(pe, t0, WITHIN_M)
    out["map_mismatch_s"] = map_mismatch_s(data, scenario)

    C = _series(data, "metrics/C")
    out["C_zero_s"] = float(weights(C[0])[C[1] == 0].sum()) if C else None
    base = data.get("state/base")
    out["base_final"] = [float(x) for x in base[1][-1]] if base is not None and len(base[0]) else None
    return out


def write_summary(run_dir: str | Path, summary: dict[str, Any]) -> Path:
    """Write ``run_dir/summary.json``; returns its path."""
    p = Path(run_dir) / "summary.json"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(_finite(summary), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return p


def finish_recording(run_dir: Path, scenario: Scenario, wall_s: float) -> dict:
    """Read the recording ``run_dir/telemetry.rrd`` back, write summary.json and the scenario beside it; returns the
    summary (the end of every recorded run, in-process or distributed)."""
    from deploy.telemetry.recording import read_all, save_run_metadata

    save_run_metadata(run_dir, scenario)
    summary = summarise(read_all(run_dir / "telemetry.rrd"), scenario, wall_s)
    write_summary(run_dir, summary)
    return summary


def _finite(x: Any) -> Any:
    """JSON has no NaN or infinity: those become null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
