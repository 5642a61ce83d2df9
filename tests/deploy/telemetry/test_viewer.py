"""What a user sees: the real Rerun viewer renders a recording under Xvfb, and the robot is in the 3-D scene.

``rerun --headless`` cannot get a render context from this machine's software renderer; under Xvfb (a
virtual X display) with Mesa's Vulkan driver the ordinary viewer renders, and ``--screenshot-to`` writes
the window to a PNG. The test skips only where Xvfb is not installed (`.ci/run` installs it with apt).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.zenoh_config import free_port
from deploy.telemetry import urdf

RERUN = Path(sys.executable).parent / "rerun"
XVFB = shutil.which("Xvfb")


@pytest.fixture(scope="module")
def display(tmp_path_factory):
    """A private Xvfb display (Xvfb picks a free number and writes it to -displayfd)."""
    if XVFB is None:
        pytest.skip("Xvfb is not installed (apt-get install -y xvfb mesa-vulkan-drivers; .ci/run does it)")
    if not RERUN.exists():
        pytest.skip(f"no rerun viewer at {RERUN}")
    r, w = os.pipe()
    proc = subprocess.Popen([XVFB, "-displayfd", str(w), "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        pytest.fail("Xvfb started but gave no display number")
    try:
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(10)


def screenshot(rrd: Path, png: Path, display: str, runtime: Path, *extra: Path) -> np.ndarray:
    """The viewer's window with ``rrd`` (and ``extra`` files: a blueprint) loaded, as an (h, w, 3) uint8 array."""
    runtime.mkdir(mode=0o700, exist_ok=True)
    env = {**os.environ, "DISPLAY": display, "XDG_RUNTIME_DIR": str(runtime)}
    env.pop("WAYLAND_DISPLAY", None)
    r = subprocess.run([str(RERUN), "--bind", "127.0.0.1", "--port", str(free_port()), "--window-size", "1500x950",
                        "--screenshot-to", str(png), str(rrd), *map(str, extra)], env=env, capture_output=True,
                       text=True, timeout=400)
    assert r.returncode == 0 and png.exists(), r.stderr[-2000:]
    import matplotlib.image as mpimg

    return (mpimg.imread(str(png))[..., :3] * 255).astype(np.uint8)


def hue(rgb) -> float:
    """Hue [deg] of an rgb triple (0..1 or 0..255)."""
    import colorsys

    c = np.asarray(rgb[:3], dtype=float)
    return 360.0 * colorsys.rgb_to_hsv(*(c / max(c.max(), 1e-9)))[0]


def near(img: np.ndarray, rgba: tuple[float, ...], tol_deg: float = 15.0) -> np.ndarray:
    """Mask of the pixels of a URDF material's hue (within ``tol_deg``), lit or in shade: the viewer draws the
    shapes shaded and partly see-through over the grid, which changes brightness and saturation, not hue."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(img.astype(float) / 255.0)
    d = np.abs((360.0 * hsv[..., 0] - hue(rgba) + 180.0) % 360.0 - 180.0)
    return (d < tol_deg) & (hsv[..., 1] > 0.25) & (hsv[..., 2] > 0.15)


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_the_viewer_shows_the_robot_as_solids_in_the_scene(synthetic, tmp_path, display):
    img = screenshot(synthetic.rrd, tmp_path / "viewer.png", display, tmp_path / "xdg")
    h, w, _ = img.shape
    assert h >= 900 and w >= 1400
    scene = img[int(0.06 * h):int(0.95 * h), : int(0.58 * w)]  # the 3-D view: the left three fifths
    plots = img[int(0.06 * h):, int(0.62 * w):]
    arm, base = near(scene, urdf.COLOURS["arm"]), near(scene, urdf.COLOURS["base"])
    # solids, not lines: tens of thousands of pixels of the base (its footprint and trail are thin lines of that
    # hue), thousands of the arm (a hue nothing else in the scene has)
    assert arm.sum() > 3000, f"arm: {arm.sum()} pixels of its hue in the scene"
    assert base.sum() > 20000, f"base: {base.sum()} pixels of its hue in the scene"
    ys, xs = np.nonzero(arm)
    yb, xb = np.nonzero(base)
    assert np.median(ys) < np.median(yb), "the arm stands above its base"
    assert abs(np.median(xs) - np.median(xb)) < 0.25 * scene.shape[1], "arm and base are one robot"
    assert len(np.unique(plots.reshape(-1, 3), axis=0)) > 50  # the plots are drawn too, not a flat fill


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_the_trails_are_there_when_the_recording_opens(synthetic, tmp_path, display):
    """The recording opens at its end (the blueprint's "following"): the gripper's trail of the whole run is drawn.
    The same recording opened at its start (a blueprint paused there, as the viewer opened it before) has none."""
    from deploy.telemetry.blueprint import GRIPPER_COLOUR, blueprint
    from deploy.telemetry.sink import APP_ID

    start = tmp_path / "start.rbl"
    blueprint(synthetic.scenario, play_state="paused").save(APP_ID, start)
    at_end = screenshot(synthetic.rrd, tmp_path / "end.png", display, tmp_path / "xdg")
    at_start = screenshot(synthetic.rrd, tmp_path / "start.png", display, tmp_path / "xdg", start)

    def trail(img: np.ndarray) -> int:  # pixels of the gripper trail's hue in the 3-D scene
        h, w, _ = img.shape
        return int(near(img[int(0.06 * h):int(0.95 * h), : int(0.58 * w)], GRIPPER_COLOUR, tol_deg=8.0).sum())

    assert trail(at_end) > trail(at_start) + 2000, (trail(at_end), trail(at_start))
