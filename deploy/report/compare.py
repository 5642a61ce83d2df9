"""``remanip compare``: one scenario with and without odometry compensation, same seed, side by side (issue 10).

Both runs are ordinary recorded in-process runs (``DIR/off`` and ``DIR/on``); every figure is read back from
their recordings. The comparison gives, for each: RMS and max true gripper error, the amplitude of the
error spectrum at the odometry rate (5 Hz) and that line's prominence, and how far the two base paths
are apart (the base must not notice the arm's estimator). ``DIR/comparison.json`` and
``DIR/comparison.png`` keep them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from common.scenario import Scenario
from deploy.report.figures import figure
from deploy.report.summary import spectrum
from deploy.simulate import simulate
from deploy.telemetry.recording import read_all

KEYS = ("completed", "gripper_error_rms", "gripper_error_max", "error_odom_peak_hz", "error_odom_amplitude",
        "error_line_prominence", "clearance_min", "R_L_entries", "dead_zone_still_s")


def base_path_gap(a: dict, b: dict) -> float:
    """Largest distance [m] between the two true base paths at equal times (over the shorter run)."""
    (ta, pa), (tb, pb) = a["state/base"], b["state/base"]
    t = ta[ta <= tb[-1]]
    bx, by = np.interp(t, tb, pb[:, 0]), np.interp(t, tb, pb[:, 1])
    return float(np.max(np.hypot(pa[: len(t), 0] - bx, pa[: len(t), 1] - by)))


def compare(scenario: Scenario, out: Path, duration: float | None = None) -> dict:
    """Run ``scenario`` with compensation off and on; write and return the comparison."""
    runs, data = {}, {}
    for label, on in (("off", False), ("on", True)):
        sc = scenario.with_params(arm=dataclasses.replace(scenario.params.arm, odometry_compensation=on))
        res = simulate(sc, duration=duration, record=out / label)
        runs[label] = {k: res.summary.get(k) for k in KEYS}
        data[label] = read_all(out / label / "telemetry.rrd")
    off, on = runs["off"], runs["on"]
    cmp = {
        "scenario": scenario.name, "seed": scenario.seed, "off": off, "on": on,
        "rms_ratio": on["gripper_error_rms"] / off["gripper_error_rms"],
        "max_ratio": on["gripper_error_max"] / off["gripper_error_max"],
        "odom_peak_cut": off["error_odom_amplitude"] / max(on["error_odom_amplitude"], 1e-12),
        "base_path_gap_m": base_path_gap(data["off"], data["on"]),
    }
    (out / "comparison.json").write_text(json.dumps(cmp, indent=2) + "\n", encoding="utf-8")
    plot(data, scenario, out / "comparison.png")
    return cmp


def plot(data: dict, sc: Scenario, file: Path) -> Path:
    """Error spectra (log scale) and base paths of both runs."""
    fig, (ax1, ax2) = figure(9.0, 7.5, rows=2)
    styles = {"off": ("tab:red", "paper (no compensation)"), "on": ("tab:blue", "odometry compensation")}
    for label, d in data.items():
        colour, name = styles[label]
        t, e = d["metrics/gripper_error"]
        f, A = spectrum(t, e[:, 0])
        ax1.semilogy(f[1:], 1e3 * A[1:], color=colour, lw=0.8, label=name)
        b = d["state/base"][1]
        ax2.plot(b[:, 0], b[:, 1], color=colour, lw=1.2, label=f"base, {name}")
    ax1.axvline(sc.params.rates.odom_hz, color="k", ls="--", lw=0.8, label="odometry rate")
    ax1.set(xlim=(0, 20), xlabel="frequency [Hz]", ylabel="amplitude [mm]",
            title=f"{sc.name}: spectrum of the true gripper error")
    ax1.legend(fontsize=8)
    ax2.set(xlabel="x [m]", ylabel="y [m]", title="base paths", aspect="equal")
    ax2.legend(fontsize=8)
    fig.savefig(file)
    return file
