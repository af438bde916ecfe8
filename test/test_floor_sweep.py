"""bench/floor_sweep.py's run specs (docs/algorithms.md C.5's tables are made with it), and one short
run through its worker against bench/floor_tracking.py's own judge of the same scenario."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import floor_sweep  # noqa: E402
import floor_tracking  # noqa: E402

from swarm_tracking.core.scenario import load_scenario  # noqa: E402


def test_run_specs_expand_to_one_run_per_seed_and_a_malformed_one_names_itself():
    runs = floor_sweep.parse_runs(["default:1,2", "one_slow_target:2@600", "default:3x9"])
    assert [floor_sweep.label(r) for r in runs] == [
        "default:1@1200",
        "default:2@1200",
        "one_slow_target:2@600",
        "default:3@1200x9",
    ]
    for bad in ("default", "default:", "default:1;2", "default:1@", "default:a"):
        with pytest.raises(SystemExit, match=f"run {bad!r}"):
            floor_sweep.parse_runs([bad])


def test_a_sweep_row_is_floor_trackings_judge_of_that_run_with_its_overrides():
    """The worker hands the spec's seed and robot count to the scenario and the --set overrides to
    the robots: a 9-robot seed-4 run of 40 ticks with position_gain 2 gives floor_tracking.run's own
    figures for that scenario and those overrides, and differs from the defaults' run."""
    run = floor_sweep.parse_runs(["default:4@40x9"])[0]
    overrides = {"hybrid_servo": {"position_gain": 2.0}}
    row = floor_sweep.one_run((run, overrides))
    scenario = load_scenario("default", {"seed": 4, "robots.count": 9})
    reference = floor_tracking.run(scenario, 40, {**overrides, "nekf_estimator": {"shadow_ekf": False}})
    assert row["final_mean"] == reference["final_mean"]
    assert row["final"] == reference["final"]
    assert len(row["final"]["nearest_m"]) == len(scenario.targets)
    defaults = floor_sweep.one_run((run, {}))
    assert defaults["final"] != row["final"]
