"""A run directory, read back: ``telemetry.rrd`` (Rerun) and ``scenario.json``.

:func:`read_scalars` / :func:`read_all` read the ``rr.Scalars`` entities of a recording on the
``sim_time`` timeline (:func:`read_strips` a ``rr.LineStrips3D`` one, such as ``world/landmarks/matched``) with
:class:`rerun.chunk.RrdReader`, so reports and summaries are built
from what was recorded, never from memory of the run. Times come back in seconds (Rerun
stores durations in integer nanoseconds, so a time is exact to 1 ns); values exactly as logged.

:func:`save_run_metadata` writes the scenario as ``scenario.json`` in the mapping form that
:func:`common.scenario.from_dict` reads, so :func:`load_run_metadata` rebuilds the very scenario
of the run (obstacles, parameters, path) even when it was changed on the command line.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from rerun.chunk import RrdReader

from common import scenario as scenario_mod
from common.errors import RemanipError
from common.scenario import Scenario

TIMELINE = "sim_time"
SCALARS = "Scalars:scalars"
STRIPS, LABELS = "LineStrips3D:strips", "LineStrips3D:labels"
RRD_NAME, SCENARIO_NAME, SUMMARY_NAME = "telemetry.rrd", "scenario.json", "summary.json"


class RecordingError(RemanipError, ValueError):
    """A recording cannot be read, or lacks what was asked of it."""


def _chunks(rrd_path: str | Path):
    p = Path(rrd_path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such recording")
    try:
        return RrdReader(p).stream()
    except (ValueError, OSError, RuntimeError) as e:
        raise RecordingError(f"{p}: cannot read the recording: {e}") from None


def _collect(rrd_path: str | Path, want: str | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for chunk in _chunks(rrd_path):
        if chunk.is_static:
            continue
        path = chunk.entity_path.lstrip("/")
        if want is not None and path != want:
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if SCALARS not in names or TIMELINE not in names:
            continue
        col = rb.column(SCALARS)
        t_ns = rb.column(TIMELINE).cast(pa.int64()).fill_null(0).to_numpy(zero_copy_only=False)
        lengths = pc.list_value_length(col).fill_null(0).to_numpy(zero_copy_only=False)
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(float)
        parts.setdefault(path, []).append((t_ns, lengths, flat))
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for path, chunks in parts.items():
        t_ns = np.concatenate([c[0] for c in chunks])
        lengths = np.concatenate([c[1] for c in chunks])
        flat = np.concatenate([c[2] for c in chunks])
        if not np.any(lengths):
            continue
        k = int(np.bincount(lengths[lengths > 0]).argmax())  # rows of another width (or cleared rows) are left out
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        keep = np.flatnonzero(lengths == k)
        v = flat[starts[keep, None] + np.arange(k)]
        t = t_ns[keep]
        order = np.argsort(t, kind="stable")
        out[path] = (t[order] * 1e-9, v[order])
    return out


def read_scalars(rrd_path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t [s] (n,), values (n, k))`` of the Scalars entity ``entity`` on ``sim_time``, sorted by time."""
    entity = entity.lstrip("/")
    got = _collect(rrd_path, entity)
    if entity not in got:
        raise RecordingError(f"{rrd_path}: no Scalars entity {entity!r} on timeline {TIMELINE!r}")
    return got[entity]


def read_all(rrd_path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every Scalars entity of the recording: ``{entity: (t [s], values (n, k))}``."""
    return _collect(rrd_path, None)


def read_strips(rrd_path: str | Path, entity: str) -> list[tuple[float, list[np.ndarray], list[str]]]:
    """The rows of the ``rr.LineStrips3D`` entity ``entity`` on ``sim_time``, sorted by time: ``(t [s], strips
    ((k, 3) [m] each), labels)``; a row logged empty (cleared) has no strips. Raises RecordingError if there is none."""
    entity = entity.lstrip("/")
    rows: list[tuple[int, list[np.ndarray], list[str]]] = []
    for chunk in _chunks(rrd_path):
        if chunk.is_static or chunk.entity_path.lstrip("/") != entity:
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if STRIPS not in names or TIMELINE not in names:
            continue
        t_ns = rb.column(TIMELINE).cast(pa.int64()).fill_null(0).to_numpy(zero_copy_only=False)
        labels = rb.column(LABELS).to_pylist() if LABELS in names else [None] * len(t_ns)
        for t, strips, lab in zip(t_ns.tolist(), rb.column(STRIPS).to_pylist(), labels, strict=True):
            rows.append((t, [np.asarray(s, dtype=float).reshape(-1, 3) for s in strips or []], list(lab or [])))
    if not rows:
        raise RecordingError(f"{rrd_path}: no LineStrips3D entity {entity!r} on timeline {TIMELINE!r}")
    rows.sort(key=lambda r: r[0])
    return [(t * 1e-9, s, lab) for t, s, lab in rows]


def entity_paths(rrd_path: str | Path) -> dict[str, list[str]]:
    """``{entity: timelines}`` of every entity in the recording (static ones have no timeline)."""
    out: dict[str, set[str]] = {}
    for chunk in _chunks(rrd_path):
        out.setdefault(chunk.entity_path.lstrip("/"), set()).update(chunk.timeline_names)
    return {k: sorted(v) for k, v in out.items()}


# ---------------------------------------------------------------- the scenario of a run

def _plain(v: Any) -> Any:
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The mapping (TOML / JSON shaped) that :func:`common.scenario.from_dict` turns back into ``sc``."""
    def typed(obj: Any, kinds: dict[str, tuple[type, dict[str, Any]]]) -> dict[str, Any]:
        for name, (cls, spec) in kinds.items():
            if type(obj) is cls:
                return {"type": name, **{k: _plain(getattr(obj, k)) for k in spec}}
        raise RecordingError(f"cannot save a {type(obj).__name__} in a scenario")

    d: dict[str, Any] = {"name": sc.name, "description": sc.description, "seed": sc.seed,
                         "duration": sc.duration, "repeat": sc.repeat,
                         "path": typed(sc.path, scenario_mod.PATH_TYPES),
                         "obstacles": [typed(o, scenario_mod.OBSTACLE_TYPES) for o in sc.obstacles],
                         "start": {"base": list(sc.base_start)}}
    if sc.q_start is not None:
        d["start"]["q"] = list(sc.q_start)
    world: dict[str, Any] = {"start_error": list(sc.start_error)}
    if sc.world_obstacles is not None:
        world["obstacles"] = [typed(o, scenario_mod.OBSTACLE_TYPES) for o in sc.world_obstacles]
    d["world"] = world
    for section in scenario_mod.SECTIONS:
        obj = getattr(sc.params, section)
        d[section] = {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    return d


def make_run_dir(run_dir: str | Path) -> Path:
    """Create the directory of a run's files (parents too) and check that a file can be written in it; a
    :class:`RecordingError` says why not (a file in the way, no permission, a read-only file system)."""
    p = Path(run_dir)
    try:
        p.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=p, prefix=".remanip-write-test-").close()
    except FileExistsError:
        raise RecordingError(f"{p}: not a directory (a file of that name is in the way)") from None
    except OSError as e:
        raise RecordingError(f"{p}: cannot write there: {e.strerror or e}") from None
    return p


def save_run_metadata(run_dir: str | Path, scenario: Scenario) -> Path:
    """Write ``run_dir/scenario.json`` (what ``remanip report`` needs besides the recording)."""
    p = Path(run_dir) / SCENARIO_NAME
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(scenario_to_dict(scenario), indent=2) + "\n", encoding="utf-8")
    return p


def load_run_metadata(run_dir: str | Path) -> Scenario:
    """The scenario of a recorded run, from ``run_dir/scenario.json`` (validated again on the way in)."""
    p = Path(run_dir) / SCENARIO_NAME
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{run_dir}: no {SCENARIO_NAME} (written by simulate/run --record)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise RecordingError(f"{p}: cannot read: {e}") from None
    return scenario_mod.from_dict(d, name=d.get("name", "scenario"), src=str(p))
