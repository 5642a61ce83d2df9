"""One supervised child process (:class:`Supervised`), shared by the launcher of ``remanip run``
(:class:`deploy.run.topology.Child`) and the fault suite's system (:class:`deploy.faults.system.Proc`).

A child runs in its own session and process group (so that a signal to the group reaches whatever it started,
and a Ctrl-C of the terminal reaches only the supervisor), with stdin closed, stdout and stderr appended to its
log, unbuffered Python output (the log is read live), and ``--parent-pid`` so that it exits with its supervisor.
:meth:`Supervised.start` may be called again after the process exited (a restart): the log keeps every run, each
after a ``---- start N: argv`` line.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path


def child_env() -> dict[str, str]:
    """The environment of a child process: this one's, with unbuffered Python output (its log is read live)."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def describe_exit(code: int | None) -> str:
    """A Popen return code in words."""
    if code is None:
        return "running"
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exited with status {code}"


def group_alive(pgid: int) -> bool:
    """Whether any process of process group ``pgid`` is left."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - exists, not ours
        return True
    return True


class Supervised:
    """One child process ``name`` running ``argv`` (``--parent-pid`` is added), output appended to ``log``."""

    def __init__(self, name: str, argv: list[str], log: Path) -> None:
        self.name, self.argv, self.log = name, argv, log
        self.proc: subprocess.Popen | None = None  #: the current (or last) run
        self.starts = 0
        self.history: list[subprocess.Popen] = []  #: every run, the current one last

    def start(self) -> None:
        with open(self.log, "ab") as out:
            out.write(f"---- start {self.starts + 1}: {' '.join(self.argv)}\n".encode())
            out.flush()
            self.proc = subprocess.Popen([*self.argv, "--parent-pid", str(os.getpid())], stdin=subprocess.DEVNULL,
                                         stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                         env=child_env())
        self.starts += 1
        self.history.append(self.proc)

    @property
    def pid(self) -> int:
        assert self.proc is not None, f"{self.name} was never started"
        return self.proc.pid

    def poll(self) -> int | None:
        """The exit status of the current run (None: running, or never started)."""
        return None if self.proc is None else self.proc.poll()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        """``sig`` to the process itself, if it is running."""
        if self.running():
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def signal_group(self, sig: int) -> None:
        """``sig`` to its whole process group (what it started too), even after the process itself exited."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def text(self) -> str:
        """The whole log ("" if it cannot be read)."""
        try:
            return self.log.read_text(errors="replace")
        except OSError:
            return ""

    def tail(self, n: int) -> list[str]:
        """The last ``n`` lines of the log."""
        return self.text().splitlines()[-n:]


def stop_stage(children: Iterable[Supervised], timeout: float,
               on_kill: Callable[[Supervised], None] | None = None) -> list[Supervised]:
    """One stage of a staged stop: SIGTERM to the process group of every running child, then, ``timeout`` [s]
    later, SIGKILL to each still running (``on_kill(child)`` first); returns the children that were killed."""
    running = [c for c in children if c.running()]
    for c in running:
        c.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    killed: list[Supervised] = []
    for c in running:
        try:
            c.proc.wait(max(0.0, deadline - time.monotonic()))  # type: ignore[union-attr]
        except subprocess.TimeoutExpired:
            if on_kill is not None:
                on_kill(c)
            c.signal_group(signal.SIGKILL)
            c.proc.wait()  # type: ignore[union-attr]
            killed.append(c)
    return killed
