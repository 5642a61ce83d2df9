"""``remanip report DIR``: the paper's figures (Figures 5 to 7) from a recorded run, as PNG files.

Everything is read back from ``DIR/telemetry.rrd`` (:mod:`deploy.telemetry.recording`) and the scenario
from ``DIR/scenario.json``, never from memory of the run:

- ``paths.png``: base and gripper paths in the xy-plane, the reference path, each obstacle with
  its R_L / R_U circles, and lines joining simultaneous base and gripper positions (every ~1 s);
- ``distance.png``: reference-base distance, cylindrical ||r~_dgb|| and spherical ||r_dgb||,
  against the reference's x, with the dead zone (R_LG..R_UG) shaded and R_min, R_max drawn;
- ``error.png``: the true (and estimated) gripper error against the reference's x (the paper's Figure 7),
  the same against time, and its amplitude spectrum with the odometry rate (5 Hz in the paper) marked.

Series that can coincide (cylindrical and spherical distance; true and estimated error) are drawn as a
wide light band under a thin dark line, so that neither hides the other. A run that did not complete its
path (a partial recording: stopped, timed out) says so, with the s it reached, in every title.

matplotlib draws on the Agg canvas directly (no pyplot state, no display); its cache goes to
``MPLCONFIGDIR``, a temporary directory unless set.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from common.frames import base_positions
from common.scenario import Scenario
from deploy.report.summary import F_MIN, spectral_line, spectral_peak, spectrum
from deploy.telemetry import scene
from deploy.telemetry.recording import RRD_NAME, RecordingError, load_run_metadata, read_all

Data = dict[str, tuple[np.ndarray, np.ndarray]]
NEEDED = ("state/base", "state/gripper", "state/ref", "metrics/ref_base_cyl", "metrics/ref_base_sph",
          "metrics/gripper_error")


def figure(w: float, h: float, rows: int = 1):
    os.environ.setdefault("MPLCONFIGDIR", str(Path(tempfile.gettempdir()) / "remanip-matplotlib"))
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]


def _style(ax, xlabel: str, ylabel: str, title: str) -> None:
    """Axis labels, title, legend and grid, the same on every figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", fontsize=7)
    ax.grid(alpha=0.3)


def _at(t_from: np.ndarray, v_from: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Columns of ``v_from`` sampled at times ``t`` [s] (linear interpolation)."""
    return np.column_stack([np.interp(t, t_from, v_from[:, j]) for j in range(v_from.shape[1])])


def progress(data: Data) -> float | None:
    """The largest path progress s reached in the recording (None without a reference)."""
    if "metrics/s" not in data or not len(data["metrics/s"][1]):
        return None
    return float(np.max(data["metrics/s"][1][:, 0]))


def title(sc: Scenario, data: Data, what: str) -> str:
    """``<scenario>: <what>``, and, for a run that did not complete its path, how far it went."""
    s = progress(data)
    partial = "" if s is None or s >= 1.0 - 1e-9 else f" (partial run: path not completed, s reached {s:.2f})"
    return f"{sc.name}: {what}{partial}"


def _x_of_reference(data: Data, t: np.ndarray) -> np.ndarray:
    """The reference's x [m] at times ``t`` [s] (the paper's abscissa for Figures 6 and 7)."""
    tr, r_dg = data["state/ref"]
    return np.interp(t, tr, r_dg[:, 0])


def _pair(ax, x, under: np.ndarray, over: np.ndarray, labels: tuple[str, str], colours: tuple[str, str],
          scale: float = 1.0, x_over=None) -> None:
    """Two series that may coincide, both readable: ``under`` as a wide light band, ``over`` as a thin dark line
    drawn on top of it (where they coincide the line runs inside the band)."""
    ax.plot(x, scale * under, color=colours[0], lw=3.5, alpha=0.45, solid_capstyle="butt", label=labels[0],
            zorder=2)
    ax.plot(x if x_over is None else x_over, scale * over, color=colours[1], lw=0.9, label=labels[1], zorder=3)


def paths_figure(data: Data, sc: Scenario, join_every_s: float = 1.0):
    """Figure 5: base and gripper paths with obstacle circles and joining lines."""
    P = sc.params.paper
    fig, (ax,) = figure(9.0, 5.0)
    ref = sc.path.sample(400)
    ax.plot(ref[:, 0], ref[:, 1], color="0.6", lw=1, ls="--", label="reference path p(s)")
    for i, o in enumerate(sc.obstacles):
        body = scene.outline(o, 0.0)
        ax.fill(body[:, 0], body[:, 1], color="tab:red", alpha=0.6, label="obstacle" if i == 0 else None)
        for m, ls, name in ((P.R_L, "-", "R_L"), (P.R_U, ":", "R_U")):
            c = scene.outline(o, m)
            ax.plot(c[:, 0], c[:, 1], color="tab:red", lw=1, ls=ls,
                    label=f"{name} = {m:g} m from the surface" if i == 0 else None)
    tb, base = data["state/base"]
    tg, grip = data["state/gripper"]
    rb = base_positions(base, sc.params.plant.mount_xy)
    ax.plot(rb[:, 0], rb[:, 1], color="tab:blue", lw=1.5, label="base r_b")
    ax.plot(grip[:, 0], grip[:, 1], color="tab:green", lw=1.2, label="gripper r_g")
    tj = np.arange(max(tb[0], tg[0]), min(tb[-1], tg[-1]) + 1e-9, join_every_s)
    if len(tj):
        b, g = _at(tb, rb, tj), _at(tg, grip, tj)
        for k in range(len(tj)):
            ax.plot([b[k, 0], g[k, 0]], [b[k, 1], g[k, 1]], color="0.3", lw=0.5,
                    label=f"simultaneous positions (every {join_every_s:g} s)" if k == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax, "world x [m]", "world y [m]", title(sc, data, "base and gripper paths"))
    return fig


def distance_figure(data: Data, sc: Scenario):
    """Figure 6: reference-base distance against the reference's x, with the dead zone. The cylindrical and
    spherical distances coincide whenever the reference is at shoulder height: the spherical one is drawn as a
    thin line over a wide band of the cylindrical one, so both stay visible."""
    P = sc.params.paper
    fig, (ax,) = figure(9.0, 4.0)
    tc, cyl = data["metrics/ref_base_cyl"]
    ts, sph = data["metrics/ref_base_sph"]
    _pair(ax, _x_of_reference(data, tc), cyl[:, 0], sph[:, 0], ("cylindrical ||r~_dgb||", "spherical ||r_dgb||"),
          ("tab:blue", "darkgreen"), x_over=_x_of_reference(data, ts))
    ax.axhspan(P.R_LG, P.R_UG, color="0.85", label=f"dead zone R_LG..R_UG ({P.R_LG:g}..{P.R_UG:g} m)", zorder=1)
    for v, ls, name in ((P.R_min, "-", "R_min"), (P.R_LA, ":", "R_LA"), (P.R_UA, ":", "R_UA"), (P.R_max, "-", "R_max")):
        ax.axhline(v, color="tab:red" if ls == "-" else "0.4", lw=0.9, ls=ls)
        ax.annotate(f"{name}", (1.0, v), xycoords=("axes fraction", "data"), xytext=(3, -3),
                    textcoords="offset points", fontsize=7)
    _style(ax, "reference x [m]", "reference-base distance [m]", title(sc, data, "reference-base distance"))
    return fig


def error_figure(data: Data, sc: Scenario):
    """Figure 7: the gripper error against the reference's x (as in the paper), against time, and its amplitude
    spectrum (odometry rate marked). The arm's estimate is a wide light band under the true error's thin line."""
    fig, (ax_x, ax_t, ax_f) = figure(9.0, 8.5, rows=3)
    t, e = data["metrics/gripper_error"]
    est = data.get("metrics/gripper_error_est")
    labels, colours = ("arm's estimate ||r_dg - r_g,est||", "true ||r_dg - r_g||"), ("tab:blue", "darkred")
    for ax, x_of in ((ax_x, lambda tt: _x_of_reference(data, tt)), (ax_t, lambda tt: tt)):
        if est is not None:
            _pair(ax, x_of(est[0]), est[1][:, 0], e[:, 0], labels, colours, scale=1e3, x_over=x_of(t))
        else:
            ax.plot(x_of(t), 1e3 * e[:, 0], color=colours[1], lw=0.9, label=labels[1])
    _style(ax_x, "reference x [m]", "gripper error [mm]", title(sc, data, "gripper error (Figure 7)"))
    _style(ax_t, "time [s]", "gripper error [mm]", "the same against time")
    f, a = spectrum(t, e[:, 0])
    odom = sc.params.rates.odom_hz
    f_hi = min(f[-1] if len(f) else 10.0, 4 * odom)
    shown = (f >= F_MIN) & (f <= f_hi)
    ax_f.semilogy(f[shown], 1e3 * np.maximum(a[shown], 1e-12), color="darkred", lw=0.8)
    ax_f.axvline(odom, color="0.3", ls="--", lw=0.9, label=f"odometry rate {odom:g} Hz")
    fp, ap = spectral_peak(t, e[:, 0])
    if fp is not None:
        ax_f.plot([fp], [1e3 * ap], "o", color="k", ms=4, label=f"largest peak: {fp:.2f} Hz, {1e3 * ap:.3f} mm")
    fl, prominence = spectral_line(t, e[:, 0])
    if fl is not None:
        al = float(np.interp(fl, f, a))
        ax_f.plot([fl], [1e3 * al], "s", color="k", mfc="none", ms=7,
                  label=f"largest line: {fl:.2f} Hz, {1e3 * al:.3f} mm ({prominence:.0f}x its surroundings)")
    ax_f.set_xlim(0.0, f_hi)
    ax_f.set_xlabel("frequency [Hz]")
    ax_f.set_ylabel("error amplitude [mm]")
    ax_f.set_title(f"spectrum of the true gripper error (linear trend removed, Hann window; f >= {F_MIN:g} Hz)")
    ax_f.legend(loc="best", fontsize=7)
    ax_f.grid(alpha=0.3)
    return fig


def _save(fig, out: Path) -> Path:
    fig.savefig(out)
    return out


def plot_paths(data: Data, sc: Scenario, out: Path, join_every_s: float = 1.0) -> Path:
    """Write :func:`paths_figure` to ``out``."""
    return _save(paths_figure(data, sc, join_every_s), out)


def plot_distance(data: Data, sc: Scenario, out: Path) -> Path:
    """Write :func:`distance_figure` to ``out``."""
    return _save(distance_figure(data, sc), out)


def plot_error(data: Data, sc: Scenario, out: Path) -> Path:
    """Write :func:`error_figure` to ``out``."""
    return _save(error_figure(data, sc), out)


def make_report(run_dir: str | Path, out_dir: str | Path | None = None,
                on_step: Callable[[str], None] | None = None) -> list[Path]:
    """Write paths.png, distance.png and error.png for the run in ``run_dir``; returns their paths. ``on_step``
    is told each step as it starts (a progress line)."""
    step = on_step or (lambda _text: None)
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir
    out.mkdir(parents=True, exist_ok=True)
    sc = load_run_metadata(run_dir)
    step(f"reading {RRD_NAME}")
    data = read_all(run_dir / RRD_NAME)
    missing = [e for e in NEEDED if e not in data or len(data[e][0]) < 2]
    if missing:
        raise RecordingError(f"{run_dir / RRD_NAME}: too little data for the figures, missing {', '.join(missing)}")
    files = []
    for name, plot in (("paths.png", plot_paths), ("distance.png", plot_distance), ("error.png", plot_error)):
        step(f"drawing {name}")
        files.append(plot(data, sc, out / name))
    return files
