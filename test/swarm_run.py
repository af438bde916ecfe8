"""Start world_sim and N robot processes (one `robot` process per robot), wait for the world to
finish, stop every robot, and return world_sim's summary. Real processes, real DDS.

Also the one home of a test run's world_sim command line (:func:`world_sim_command`), which
bag_run.py and test_multihost.py use too."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Sequence
from pathlib import Path

from rosproc import executable, start, stop


def param_args(*params: str) -> list[str]:
    """``"key:=value"`` strings as ``-p key:=value`` pairs of a ``--ros-args`` command line."""
    return [arg for param in params for arg in ("-p", param)]


def world_sim_command(
    robots: int, summary_path: Path, extra: Sequence[str] = (), startup_timeout: float = 60.0
) -> list[str]:
    """world_sim for a test run: ``robots`` robots, waiting for all of them, its summary into
    ``summary_path``; ``extra`` (raw ``--ros-args`` arguments) comes last, so its ``-p`` wins."""
    own = param_args(
        f"robots.count:={robots}",
        f"wait_for_robots:={robots}",
        f"startup_timeout:={float(startup_timeout)}",
        f"summary_path:={summary_path}",
        # a slow tick on a loaded 2-core machine must stay slow, not late (a late robot keeps
        # its last command and changes the run); a real stall still shows as a late tick
        "lockstep_timeout:=30.0",
    )
    return [executable("world_sim"), "--ros-args", *own, *extra]


def start_robots(
    robots: int, env: dict, robot_args: Sequence[str] = (), robots_per_process: int = 1
) -> list[subprocess.Popen]:
    """`robot` processes for /robot_0 .. /robot_{robots-1}: one per robot, or ``robots_per_process``
    robots to a process (as ``swarm_launch --isolation group:K`` lays them out)."""
    namespaces = [f"/robot_{i}" for i in range(robots)]
    return [
        start([executable("robot"), "--namespace", *namespaces[k : k + robots_per_process], *robot_args], env=env)
        for k in range(0, robots, robots_per_process)
    ]


def run_swarm(
    tmp_path: Path,
    env: dict,
    robots: int,
    world_params: list[str],
    timeout: float = 900.0,
    robot_args: list[str] | None = None,
    robots_per_process: int = 1,
) -> dict:
    summary_path = tmp_path / "summary.json"
    robot_procs = start_robots(robots, env, robot_args or [], robots_per_process)
    world = start(world_sim_command(robots, summary_path, world_params), env=env)
    try:
        out, err = world.communicate(timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out, err = stop(world)
        raise AssertionError(f"world_sim did not finish in {timeout} s:\n{err[-3000:]}") from exc
    finally:
        robot_logs = [stop(p) for p in robot_procs]
    assert world.returncode == 0, err[-3000:]
    for _, robot_err in robot_logs:
        assert "Traceback" not in robot_err, robot_err[-3000:]
    summary = json.loads(summary_path.read_text())
    summary["robot_logs"] = [e for _, e in robot_logs]
    return summary
