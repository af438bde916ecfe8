"""A floor run (bench/floor_report.py) made once per test session and shared by the tests that
judge a graph run against the same scenario, seed and length, on whichever pytest-xdist worker
they run (the floor is a pure function of those: no processes, no timing).

test_floor_matches_graph's three_targets run and test_lockstep_under_load's loaded run are the
same 100 ticks of config/three_targets.yaml, seed 1; each stepped that floor itself before
(12-14 s of CPU each at load 14). The first test to ask steps it into the session's shared
temporary directory under a file lock; the other reads what it wrote (the report's report.json and
world_sim's summary.json, as floor_report writes them)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

import pytest
from filelock import FileLock

from swarm_tracking.core.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor_report import floor_report  # noqa: E402


def floor_report_once(
    tmp_path_factory: pytest.TempPathFactory, scenario: str, overrides: dict, ticks: int
) -> tuple[dict, dict]:
    """The report (as report.json holds it) and world_sim-shaped summary of ``ticks`` ticks of
    ``scenario`` with ``overrides`` on the floor, stepped once per session."""
    key = hashlib.sha256(json.dumps([scenario, overrides, ticks], sort_keys=True).encode()).hexdigest()[:16]
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # each worker's basetemp is a directory of the session's
    out = root / f"floor_{scenario}_{key}"
    with FileLock(str(out) + ".lock"):
        done = out / "complete"
        if not done.exists():
            shutil.rmtree(out, ignore_errors=True)
            floor_report(load_scenario(scenario, overrides), ticks, out)
            done.write_text(json.dumps([scenario, overrides, ticks]) + "\n")
    report = json.loads((out / "report" / "report.json").read_text())
    return report, json.loads((out / "summary.json").read_text())
