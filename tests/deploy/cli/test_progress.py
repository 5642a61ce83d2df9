"""Progress on stderr: shown on a terminal (a real pseudo-terminal here), never with --quiet or into a pipe."""

from __future__ import annotations

import io
import os
import pty
import select
import shutil
import subprocess
import threading

from deploy.cli.progress import Steps
from deploy.run.topology import CLI


def _drain(fd: int, until_eof: bool = False) -> str:
    """What the pty's other side wrote: what is there now, or (``until_eof``) until it closes."""
    out = b""
    while select.select([fd], [], [], 60.0 if until_eof else 0.2)[0]:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # the other side closed
            break
        if not chunk:
            break
        out += chunk
    return out.decode(errors="replace")


def test_steps_show_on_a_terminal_only_and_not_when_quiet():
    master, slave = pty.openpty()
    try:
        with open(slave, "w", closefd=False) as tty:
            with Steps(stream=tty) as p:
                assert p.on
                p.step("simulating paper", 30.0, 150.0)
            with Steps(quiet=True, stream=tty) as p:
                assert not p.on
                p.step("not this one")
        text = _drain(master)
        assert "simulating paper" in text and "30.0/150 s" in text
        assert "not this one" not in text
    finally:
        os.close(master)
        os.close(slave)
    pipe = io.StringIO()
    with Steps(stream=pipe) as p:
        p.step("into a pipe")
    assert not p.on and pipe.getvalue() == ""


def test_report_shows_its_steps_on_a_terminal_and_prints_only_the_files(synthetic, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(synthetic.run_dir, run)
    master, slave = pty.openpty()
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(_drain(master, until_eof=True)), daemon=True)
    reader.start()  # read while the child writes: a full pty buffer would block it
    try:
        r = subprocess.run(CLI + ["report", str(run)], stdout=subprocess.PIPE, stderr=slave, text=True, timeout=300)
    finally:
        os.close(slave)
        reader.join(10)
        os.close(master)
    text = "".join(got)
    assert r.returncode == 0
    assert "drawing paths.png" in text and "drawing error.png" in text, text  # the progress line: on the terminal
    assert r.stdout.split() == [str(run / n) for n in ("paths.png", "distance.png", "error.png")]
    r = subprocess.run(CLI + ["report", str(run)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stderr == ""  # stderr not a terminal: no progress
