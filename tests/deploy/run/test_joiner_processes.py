"""``run_joiners(processes=True)``: one joiner process per join, started ``stagger`` apart, each for one join
(issue 20: telling the joiner process's share of a loss from the router's); the results in start order."""

from __future__ import annotations

import json
import time
from dataclasses import asdict

import deploy.bench.joiner as joiner
from deploy.bench.joiner import TopicResult


class FakeProc:
    started: list[tuple[float, list[str]]] = []

    def __init__(self, argv: list[str], **_kw: object) -> None:
        self.k = len(FakeProc.started)
        FakeProc.started.append((time.monotonic(), argv))
        self.returncode = 0

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        r = TopicResult("plant/scan", 10.0, 0.1, 50 + self.k, 51, 10.0, 5.0)
        return json.dumps([asdict(r)]) + "\n", ""


def test_a_process_per_join(monkeypatch):
    FakeProc.started = []
    monkeypatch.setattr(joiner.subprocess, "Popen", FakeProc)
    out = joiner.run_joiners("mesh", 7000, "r", joins=3, stagger=0.05, processes=True)
    assert [res[0].got for res in out] == [50, 51, 52]
    argvs = [a for _, a in FakeProc.started]
    assert len(argvs) == 3
    for a in argvs:
        assert a[a.index("--joins") + 1] == "1" and a[a.index("--stagger") + 1] == "0.0"
    starts = [t for t, _ in FakeProc.started]
    assert all(b - a >= 0.04 for a, b in zip(starts, starts[1:]))
