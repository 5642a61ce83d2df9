"""Reading a recording back, and the scenario of a run directory."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import rerun as rr

from common.scenario import from_dict
from deploy.scenarios import names, resolve
from deploy.telemetry.recording import (
    RecordingError,
    load_run_metadata,
    read_all,
    read_scalars,
    save_run_metadata,
    scenario_to_dict,
)


def _write(path, batches):
    rec = rr.RecordingStream("remanip-test", recording_id="t")
    rec.save(str(path))
    for entity, t, v in batches:
        rr.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t)],
                        columns=rr.Scalars.columns(scalars=np.ravel(v)).partition(np.full(len(t), np.shape(v)[1])),
                        recording=rec)
    rec.flush()
    rec.disconnect()


def test_chunks_sent_out_of_order_come_back_sorted(tmp_path):
    p = tmp_path / "a.rrd"
    _write(p, [("x/y", [2.0, 3.0], [[2.0, 20.0], [3.0, 30.0]]), ("x/y", [0.5, 1.0], [[0.5, 5.0], [1.0, 10.0]])])
    t, v = read_scalars(p, "x/y")
    assert np.array_equal(t, [0.5, 1.0, 2.0, 3.0])
    assert np.array_equal(v, [[0.5, 5.0], [1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
    assert set(read_all(p)) == {"x/y"}


def test_missing_entity_and_missing_file_are_named(tmp_path):
    p = tmp_path / "a.rrd"
    _write(p, [("x/y", [0.0], [[1.0]])])
    with pytest.raises(RecordingError, match="metrics/s"):
        read_scalars(p, "metrics/s")
    with pytest.raises(RecordingError, match="no such recording"):
        read_all(tmp_path / "nope.rrd")
    (tmp_path / "junk.rrd").write_bytes(b"not a recording")
    with pytest.raises(RecordingError):
        read_all(tmp_path / "junk.rrd")


@pytest.mark.parametrize("name", names())
def test_every_shipped_scenario_survives_the_run_directory(name, tmp_path):
    sc = resolve(name)
    d = json.loads(json.dumps(scenario_to_dict(sc)))  # through JSON, as on disk
    assert dataclasses.replace(from_dict(d, name=sc.name), source="") == dataclasses.replace(sc, source="")
    save_run_metadata(tmp_path, sc)
    assert dataclasses.replace(load_run_metadata(tmp_path), source="") == dataclasses.replace(sc, source="")


def test_changed_parameters_are_what_is_saved(tmp_path, synthetic_sc):
    sc = synthetic_sc.with_params(paper=dataclasses.replace(synthetic_sc.params.paper, R_U=0.55))
    save_run_metadata(tmp_path, sc)
    back = load_run_metadata(tmp_path)
    assert back.params.paper.R_U == 0.55 and back.params.plant.mount_xy == synthetic_sc.params.plant.mount_xy


def test_run_directory_without_scenario_is_refused(tmp_path):
    with pytest.raises(RecordingError, match="scenario.json"):
        load_run_metadata(tmp_path)

