"""``remanip sweep``: Monte Carlo over seeds and scenario parameters, on local cores or a Dask cluster.

- :mod:`deploy.sweep.plan`: the runs (scenarios x overrides x seeds), the overrides validated by the scenario's
  own rules before any run starts.
- :mod:`deploy.sweep.run`: one run, as a worker executes it (the one in-process path, :func:`deploy.simulate.simulate`).
- :mod:`deploy.sweep.backends`: a local process pool (a process a run) or a Dask ``distributed`` cluster.
- :mod:`deploy.sweep.store`: the sweep's directory (runs/<id>/summary.json, results.csv), written so that an
  interrupted sweep leaves it consistent and a rerun resumes it.
- :mod:`deploy.sweep.stats`, :mod:`deploy.sweep.figure`: each variant's median, p95 and max; the strip figure.
- :mod:`deploy.sweep.engine`: all of it in order.
"""

from __future__ import annotations

import os


def default_workers() -> int:
    """The cores this process may use (the default of ``--workers``; here, not in the backends, so that the
    command line's help needs no heavy import)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1
