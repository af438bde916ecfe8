"""Start world_sim and N robot processes (one `robot` process per robot), wait for the world to
finish, stop every robot, and return world_sim's summary. Real processes, real DDS."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from rosproc import executable, start, stop


def run_swarm(
    tmp_path: Path,
    env: dict,
    robots: int,
    world_params: list[str],
    timeout: float = 900.0,
    robot_args: list[str] | None = None,
) -> dict:
    summary_path = tmp_path / "summary.json"
    robot_procs = [
        start([executable("robot"), "--namespace", f"/robot_{i}", *(robot_args or [])], env=env) for i in range(robots)
    ]
    world = start(
        [
            executable("world_sim"),
            "--ros-args",
            "-p",
            f"robots.count:={robots}",
            "-p",
            f"wait_for_robots:={robots}",
            "-p",
            "startup_timeout:=60.0",
            "-p",
            f"summary_path:={summary_path}",
            # a slow tick on a loaded 2-core machine must stay slow, not late (a late robot keeps
            # its last command and changes the run); a real stall still shows as a late tick
            "-p",
            "lockstep_timeout:=30.0",
            *world_params,
        ],
        env=env,
    )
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
