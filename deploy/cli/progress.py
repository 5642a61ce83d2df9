"""Progress on stderr for the commands that keep a person waiting more than 2 s (``simulate``, ``compare``,
``report``, the set-up of ``soak``): one transient line, a spinner, what is being done, a bar where the step has a
known total, the time elapsed. Nothing at all with ``--quiet`` or when stderr is not a terminal (a log, a pipe, a
test), so stdout and stderr stay the same as without it.
"""

from __future__ import annotations

import sys
from typing import TextIO


def wanted(quiet: bool, stream: TextIO | None = None) -> bool:
    """Whether to show progress: not ``quiet`` and ``stream`` (stderr) is a terminal."""
    s = sys.stderr if stream is None else stream
    return not quiet and hasattr(s, "isatty") and s.isatty()


class Steps:
    """A context manager: ``with Steps(quiet) as p: p.step("reading", done, total)``. Every call is a no-op when
    progress is not :func:`wanted`."""

    def __init__(self, quiet: bool = False, stream: TextIO | None = None) -> None:
        self.on = wanted(quiet, stream)
        self._p = self._task = None
        if self.on:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self._p = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                               TextColumn("{task.fields[amount]}"), TimeElapsedColumn(),
                               console=Console(file=sys.stderr if stream is None else stream), transient=True,
                               redirect_stdout=True, redirect_stderr=False)  # prints go above the line

    def __enter__(self) -> Steps:
        if self._p is not None:
            self._p.start()
            self._task = self._p.add_task("", total=None, amount="")
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def step(self, text: str, done: float | None = None, total: float | None = None, unit: str = "s") -> None:
        """Show ``text``; with ``total``, a bar at ``done`` of it (both in ``unit``)."""
        if self._p is None or self._task is None:
            return
        amount = f"{done:.1f}/{total:.0f} {unit}" if total is not None and done is not None else ""
        self._p.update(self._task, description=text, total=total, completed=done or 0.0, amount=amount)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()
            self._p = None
