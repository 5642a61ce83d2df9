"""Where a sweep's runs execute: a local process pool (the default) or a Dask ``distributed`` cluster.

Both take the runs and yield ``(spec, outcome, total_s)`` as each run ends, in the order they end; ``total_s``
[s] is the sweep's own view of the run, from handing it out to having its outcome back. Leaving the ``with``
block early (Ctrl-C, an error) stops what is still running: the pool terminates the processes it started,
the cluster cancels the sweep's tasks.

- :class:`LocalPool`: one process for each run (``multiprocessing``, forkserver context), at most ``workers`` at
  a time. The fork server preloads :mod:`deploy.sweep.run` (numpy, Pinocchio, Rerun, the nodes), so a run's
  process starts with its imports done; it ignores SIGINT (Ctrl-C is the sweep's to handle). A process that
  dies without an answer (a crash, a kill) is that run's failure, not the pool's.
- :class:`DaskCluster`: the runs as tasks of a ``distributed.Client`` on a scheduler's address; each task runs
  in a worker process (start workers with ``--nthreads 1``: one run per process at a time). A task that fails
  outside the run (a worker lost) is that run's failure.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import time
import uuid
from collections.abc import Iterable, Iterator
from typing import Any

from common.errors import RemanipError
from deploy.sweep import default_workers
from deploy.sweep.plan import RunSpec
from deploy.sweep.run import Outcome, execute

Result = tuple[RunSpec, Outcome, float]


class BackendError(RemanipError):
    """A backend cannot be used as asked (the cluster cannot be reached, Dask is not installed)."""


def _child(spec: RunSpec, conn: Any) -> None:
    """A run's own process: execute it, send the outcome back, and end at once (``os._exit``: the interpreter's
    teardown of some 900 modules, Rerun's included, took 0.2 s a run and nothing needs it: the run's files are
    closed and its outcome sent)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = execute(spec)
    conn.send(out)
    conn.close()
    os._exit(0)


class LocalPool:
    """At most ``workers`` runs at a time, each in a process of its own."""

    overhead_measured = True  #: a run's total_s runs from its process's start to its outcome back

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or default_workers()
        if self.workers < 1:
            raise BackendError(f"--workers must be >= 1, got {self.workers}")
        self._ctx = mp.get_context("forkserver")
        self._ctx.set_forkserver_preload(["__main__", "deploy.sweep.backends"])
        self._running: dict[Any, tuple[Any, RunSpec, float, float]] = {}

    @property
    def name(self) -> str:
        return f"{self.workers} local worker process{'es' if self.workers > 1 else ''}"

    def __enter__(self) -> "LocalPool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()

    def run(self, specs: Iterable[RunSpec]) -> Iterator[Result]:
        pending = list(specs)[::-1]
        while pending or self._running:
            while pending and len(self._running) < self.workers:
                spec = pending.pop()
                recv, send = self._ctx.Pipe(duplex=False)
                proc = self._ctx.Process(target=_child, args=(spec, send), name=f"remanip-sweep {spec.run_id}")
                t0 = time.perf_counter()
                launched = time.time()
                proc.start()
                send.close()
                self._running[recv] = (proc, spec, t0, launched)
            for conn in multiprocessing.connection.wait(list(self._running)):
                proc, spec, t0, launched = self._running.pop(conn)
                try:
                    out = conn.recv()
                except (EOFError, OSError):
                    out = None
                conn.close()
                proc.join()
                if out is None:
                    out = Outcome(spec.run_id, ok=False, error=f"the run's process ended without an answer (exit "
                                  f"code {proc.exitcode})")
                if "started" in out.timing:
                    out.timing["start_s"] = out.timing["started"] - launched  # the process's start, to the run's
                yield spec, out, time.perf_counter() - t0

    def abort(self) -> None:
        """Terminate the runs still going (the processes this pool started)."""
        for conn, (proc, *_) in list(self._running.items()):
            if proc.is_alive():
                proc.terminate()
            proc.join(timeout=5)
            conn.close()
        self._running.clear()


class DaskCluster:
    """The runs as tasks on a Dask ``distributed`` scheduler (``tcp://HOST:PORT``, or a ``LocalCluster``'s)."""

    overhead_measured = False  #: every task is submitted at once: a run's total_s includes its wait in the queue

    def __init__(self, address: Any, timeout_s: float = 10.0) -> None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise BackendError("--scheduler needs Dask: pip install 'remanip[dask]'") from None
        self.address = address
        self.timeout_s = timeout_s
        self.client: Any = None
        self._futures: list[Any] = []

    @property
    def name(self) -> str:
        return f"the Dask cluster at {self.address}"

    def __enter__(self) -> "DaskCluster":
        """Connect to the scheduler (BackendError if it cannot be reached in timeout_s)."""
        from distributed import Client

        try:
            self.client = Client(self.address, timeout=f"{self.timeout_s}s")
        except (OSError, TimeoutError) as e:
            raise BackendError(f"--scheduler {self.address}: cannot connect: {e}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()
        self.client.close()

    def run(self, specs: Iterable[RunSpec]) -> Iterator[Result]:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        t0: dict[Any, tuple[RunSpec, float]] = {}
        for spec in specs:
            fut = self.client.submit(execute, spec, key=f"remanip-sweep-{token}-{spec.run_id}", pure=False)
            t0[fut.key] = (spec, time.perf_counter())
            self._futures.append(fut)
        for fut in as_completed(self._futures):
            spec, start = t0[fut.key]
            try:
                out = fut.result()
            except Exception as e:  # noqa: BLE001 - a task lost outside the run (a worker died): that run failed
                out = Outcome(spec.run_id, ok=False, error=f"{type(e).__name__}: {e}".splitlines()[0])
            fut.release()
            yield spec, out, time.perf_counter() - start
        self._futures.clear()

    def abort(self) -> None:
        """Cancel the sweep's tasks still queued or running."""
        if self._futures:
            self.client.cancel(self._futures)
            self._futures.clear()
