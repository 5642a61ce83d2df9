"""``remanip compare``: two controllers on the paper's experiment, same seed, side by side.

The default pair is paper mode (``paper.toml``: the paper's controller bit for bit) against ``tracking``
(``tracking.toml``: the same path, obstacle, start, rates and constants with the improved controller). The other
comparison, one scenario with odometry compensation off and on, is :func:`compensation_pair`.

Both runs are ordinary recorded in-process runs (``DIR/<label>``); every figure is read back from their
recordings. For each run: the arm's own error estimate ||r_dg - r_g,est|| (``metrics/gripper_error_est``, what the
paper's Figure 7 plots) and the true error (``metrics/gripper_error``), RMS and max; the amplitude of both at the
odometry rate (the 5 Hz line); path completion, clearance, R_L entries and standstill in the dead zone; and how
far the two base paths are apart (as curves). ``DIR/comparison.json`` keeps them, :func:`table` renders the one
table and ``DIR/comparison.png`` is the one figure.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from common.scenario import Scenario
from deploy.report.figures import figure
from deploy.report.summary import spectral_peak, spectrum
from deploy.simulate import simulate
from deploy.telemetry.recording import read_all

KEYS = ("completed", "t_completed", "gripper_error_est_rms", "gripper_error_est_max", "gripper_error_rms",
        "gripper_error_max", "error_odom_peak_hz", "error_odom_amplitude", "error_line_prominence",
        "clearance_min", "R_L_entries", "dead_zone_s", "dead_zone_still_s")
EST, TRUE = "metrics/gripper_error_est", "metrics/gripper_error"


def compensation_pair(sc: Scenario) -> tuple[Scenario, Scenario]:
    """The compensation pair: ``sc`` with odometry compensation off and on (labels ``off``, ``on``)."""
    off, on = (sc.with_params(arm=dataclasses.replace(sc.params.arm, odometry_compensation=v)) for v in (False, True))
    return off, on


def base_path_gap(a: dict, b: dict, n: int = 1500) -> float:
    """Largest distance [m] from a point of either true base path to the other path, as curves in the plane (the
    two runs need not keep the same pace: the tracking controller finishes sooner); each path is taken at ``n``
    points evenly spaced in time."""
    pa, pb = a["state/base"][1][:, :2], b["state/base"][1][:, :2]
    pa = pa[np.linspace(0, len(pa) - 1, min(n, len(pa))).astype(int)]
    pb = pb[np.linspace(0, len(pb) - 1, min(n, len(pb))).astype(int)]
    d = np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def odom_line(data: dict, entity: str, odom_hz: float) -> float | None:
    """Amplitude [m] of the spectrum of ``entity`` at the odometry rate (its largest peak within +-0.5 Hz)."""
    t, v = data[entity]
    return spectral_peak(t, v[:, 0], odom_hz - 0.5, odom_hz + 0.5)[1]


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a / max(b, 1e-12)


def compare(a: Scenario, b: Scenario, out: Path, duration: float | None = None,
            labels: tuple[str, str] = ("paper", "tracking"),
            on_step: Callable[[str, float | None, float | None], None] | None = None) -> dict:
    """Run ``a`` and ``b`` (same seed: ``a``'s) in-process, recorded in ``out/<label>``; write and return the
    comparison. Ratios are ``a`` over ``b`` for the 5 Hz lines (how many times ``b`` cuts them) and ``b`` over
    ``a`` for the RMS and max errors. ``on_step(text, done, total)`` is told what is being done (a progress line;
    done and total [s] of simulated time while a run is simulated, else None)."""
    step = on_step or (lambda _text, _done=None, _total=None: None)
    la, lb = labels
    b = dataclasses.replace(b, seed=a.seed)
    runs, data = {}, {}
    for label, sc in ((la, a), (lb, b)):
        res = simulate(sc, duration=duration, record=out / label,
                       on_progress=lambda t, t_max, label=label: step(f"simulating {label}", t, t_max))
        step(f"reading {label}/telemetry.rrd", None, None)
        data[label] = read_all(out / label / "telemetry.rrd")
        runs[label] = {k: res.summary.get(k) for k in KEYS}
        runs[label]["scenario"] = sc.name
        runs[label]["est_odom_amplitude"] = odom_line(data[label], EST, sc.params.rates.odom_hz)
    ra, rb = runs[la], runs[lb]
    cmp = {
        "scenarios": [a.name, b.name], "labels": [la, lb], "seed": a.seed, la: ra, lb: rb,
        "est_rms_ratio": _ratio(rb["gripper_error_est_rms"], ra["gripper_error_est_rms"]),
        "est_max_ratio": _ratio(rb["gripper_error_est_max"], ra["gripper_error_est_max"]),
        "rms_ratio": _ratio(rb["gripper_error_rms"], ra["gripper_error_rms"]),
        "max_ratio": _ratio(rb["gripper_error_max"], ra["gripper_error_max"]),
        "odom_peak_cut": _ratio(ra["error_odom_amplitude"], rb["error_odom_amplitude"]),
        "est_odom_peak_cut": _ratio(ra["est_odom_amplitude"], rb["est_odom_amplitude"]),
        "base_path_gap_m": base_path_gap(data[la], data[lb]),
    }
    (out / "comparison.json").write_text(json.dumps(cmp, indent=2) + "\n", encoding="utf-8")
    step("drawing comparison.png", None, None)
    plot(data, (la, lb), a, out / "comparison.png")
    return cmp


def _mm(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.2f} mm"


def _x(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def table(cmp: dict) -> str:
    """The comparison as one Markdown table (rows: figures; columns: the two runs and their ratio)."""
    la, lb = cmp["labels"]
    a, b = cmp[la], cmp[lb]

    def done(r: dict) -> str:
        return f"yes, t = {r['t_completed']:.1f} s" if r["completed"] and r["t_completed"] is not None else "no"

    rows = [
        ("path completed", done(a), done(b), ""),
        ("arm's error estimate, RMS", _mm(a["gripper_error_est_rms"]), _mm(b["gripper_error_est_rms"]),
         _x(cmp["est_rms_ratio"], "x {:.3f}")),
        ("arm's error estimate, max", _mm(a["gripper_error_est_max"]), _mm(b["gripper_error_est_max"]),
         _x(cmp["est_max_ratio"], "x {:.3f}")),
        ("5 Hz line of the estimate", _mm(a["est_odom_amplitude"]), _mm(b["est_odom_amplitude"]),
         _x(cmp["est_odom_peak_cut"], "{:.0f}x less")),
        ("true gripper error, RMS", _mm(a["gripper_error_rms"]), _mm(b["gripper_error_rms"]),
         _x(cmp["rms_ratio"], "x {:.3f}")),
        ("true gripper error, max", _mm(a["gripper_error_max"]), _mm(b["gripper_error_max"]),
         _x(cmp["max_ratio"], "x {:.3f}")),
        ("5 Hz line of the true error", _mm(a["error_odom_amplitude"]), _mm(b["error_odom_amplitude"]),
         _x(cmp["odom_peak_cut"], "{:.0f}x less")),
        ("least clearance (R_L entries)", f"{_x(a['clearance_min'], '{:.3f}')} m ({a['R_L_entries']})",
         f"{_x(b['clearance_min'], '{:.3f}')} m ({b['R_L_entries']})", ""),
        ("in the dead zone / standing still", f"{_x(a['dead_zone_s'], '{:.1f}')} s / "
         f"{_x(a['dead_zone_still_s'], '{:.1f}')} s", f"{_x(b['dead_zone_s'], '{:.1f}')} s / "
         f"{_x(b['dead_zone_still_s'], '{:.1f}')} s", ""),
        ("base paths, largest gap", "", f"{1e3 * cmp['base_path_gap_m']:.0f} mm", ""),
    ]
    head = f"| seed {cmp['seed']} | {la} ({a['scenario']}) | {lb} ({b['scenario']}) | {lb} / {la} |"
    lines = [head, "|---|---|---|---|"] + [f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} |" for r in rows]
    return "\n".join(lines)


def _ref_x(d: dict, t: np.ndarray) -> np.ndarray:
    """The reference's x [m] at times ``t`` [s] (state/ref)."""
    tr, r = d["state/ref"]
    return np.interp(t, tr, r[:, 0])


def plot(data: dict, labels: tuple[str, str], sc: Scenario, file: Path) -> Path:
    """One figure: the arm's error estimate and the true error against the reference's x (as the paper's
    Figure 7), the spectrum of the estimate (log scale, the odometry rate marked) and both base paths."""
    fig, (ax1, ax2, ax3, ax4) = figure(10.0, 10.0, rows=4)
    colours = dict(zip(labels, ("tab:red", "tab:blue")))
    for label in labels:
        d, c = data[label], colours[label]
        t, e = d[EST]
        ax1.plot(_ref_x(d, t), 1e3 * e[:, 0], color=c, lw=0.7, label=label)
        tt, et = d[TRUE]
        ax2.plot(_ref_x(d, tt), 1e3 * et[:, 0], color=c, lw=0.7, label=label)
        f, A = spectrum(t, e[:, 0])
        ax3.semilogy(f[1:], 1e3 * A[1:], color=c, lw=0.7, label=label)
        b = d["state/base"][1]
        ax4.plot(b[:, 0], b[:, 1], color=c, lw=1.0, label=f"base, {label}")
    ax3.axvline(sc.params.rates.odom_hz, color="k", ls="--", lw=0.8, label="odometry rate")
    for ax, xl, yl, title in (
            (ax1, "reference x [m]", "error estimate [mm]",
             "the arm's error estimate ||r_dg - r_g,est|| (the paper's Figure 7)"),
            (ax2, "reference x [m]", "true gripper error [mm]",
             "true gripper error ||r_dg - r_g|| (odometry drift included)"),
            (ax3, "frequency [Hz]", "amplitude of the estimate [mm]", "spectrum of the arm's error estimate"),
            (ax4, "world x [m]", "world y [m]", "base paths")):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(title)
        ax.legend(loc="best", fontsize=7)
        ax.grid(alpha=0.3)
    ax3.set_xlim(0, 20)
    ax4.set_aspect("equal")
    fig.savefig(file)
    return file
