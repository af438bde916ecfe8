"""A run directory's files besides the bag: world_sim's ``summary.json``, the launcher's
``launch.json`` and ``scenario.yaml``, the report's ``report.json`` (docs/architecture.md §7).

The file names are swarm_tracking.interfaces' (one home); the bag's own files (MCAP,
metadata.yaml) are report.load's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_tracking.interfaces import LAUNCH_FILE, REPORT_DIR, SCENARIO_FILE, SUMMARY_FILE

if TYPE_CHECKING:
    from swarm_tracking.core.scenario import Scenario

#: the report's own file in REPORT_DIR
REPORT_JSON = "report.json"


def run_dir(path: Path) -> Path:
    """The directory of a run: ``path`` itself, or the directory of a bare .mcap file."""
    return path if path.is_dir() else path.parent


def read_json(path: Path):
    """The JSON document at ``path``; None when it is missing or unreadable."""
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except (OSError, ValueError):
        return None


def read_summary(path: Path):
    """world_sim's end-of-run summary beside the bag at ``path`` (None when absent)."""
    return read_json(run_dir(path) / SUMMARY_FILE)


def read_launch(path: Path):
    """The launcher's launch.json beside the bag at ``path`` (None when absent)."""
    return read_json(run_dir(path) / LAUNCH_FILE)


def read_scenario_mapping(path: Path):
    """The run's scenario.yaml beside the bag at ``path`` as a plain mapping, unvalidated (None
    when absent or unreadable): the report's fault list is read from it as the launcher wrote it
    (Scenario.to_dict()), whatever the scenario model of the installed code knows."""
    import yaml

    file = run_dir(path) / SCENARIO_FILE
    try:
        data = yaml.safe_load(file.read_text()) if file.is_file() else None
    except (OSError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def default_out_dir(bag: Path) -> Path:
    """Where the report goes unless told: DIR/report/."""
    return run_dir(bag) / REPORT_DIR


def write_report(out_dir: Path, report) -> Path:
    """Write ``report`` (JSON-ready) as out_dir/report.json; return its path."""
    path = out_dir / REPORT_JSON
    path.write_text(json.dumps(report, indent=2) + "\n")
    return path


def scenario_for(bag_dir: Path, override: str | None = None) -> tuple[Scenario, str]:
    """The run's scenario: ``override``, else DIR/scenario.yaml (the launcher writes it), else
    the default scenario (said in the source string)."""
    from swarm_tracking.core.scenario import load_scenario

    if override:
        return load_scenario(override), str(override)
    candidates = [Path(bag_dir) / SCENARIO_FILE]
    if Path(bag_dir).is_file():
        candidates.insert(0, Path(bag_dir).parent / SCENARIO_FILE)
    for path in candidates:
        if path.is_file():
            return load_scenario(path), str(path)
    return load_scenario("default"), "default scenario (no scenario.yaml beside the bag)"
