"""Where ``remanip run --record`` puts the bus recorder: its own process, which every node waits for."""

from __future__ import annotations

from pathlib import Path

from deploy.run.options import RunOptions
from deploy.run.topology import UNWATCHED, Topology


def _specs(**kw):
    return {s.name: s for s in Topology.make(RunOptions(scenario_arg="paper", port=30000, **kw)).specs}


def test_the_recorder_is_its_own_process_and_the_nodes_wait_for_it(tmp_path):
    specs = _specs(record=tmp_path, bus=True)
    rec = specs["recorder"]
    assert rec.role == "recorder" and rec.role in UNWATCHED
    assert rec.argv[1:3] == ["-m", "deploy.bag"]
    assert str(Path(tmp_path).resolve() / "bus.mcap") in rec.argv
    assert rec.stage > specs["plant"].stage  # stopped after the plant: it records the final safe commands
    for kind in ("plant", "arm", "base"):
        wait = specs[kind].argv[specs[kind].argv.index("--wait-for") + 1].split(",")
        assert "recorder" in wait


def test_no_recorder_without_bus_or_record_or_under_the_secured_profile(tmp_path):
    assert "recorder" not in _specs(record=tmp_path, bus=False)
    assert "recorder" not in _specs(bus=True)
    assert "recorder" not in _specs(record=tmp_path, bus=True, secure=tmp_path / "certs")


def test_in_the_two_host_profile_it_joins_the_rt_host(tmp_path):
    specs = _specs(record=tmp_path, bus=True, two_host=True)
    rec, plant = specs["recorder"].argv, specs["plant"].argv
    assert rec[rec.index("--connect") + 1] == plant[plant.index("--connect") + 1]
