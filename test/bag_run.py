"""Start a short recorded run for the bag tests: swarm_record, N `robot` processes and world_sim
(lockstep), world_sim held at its start gate until the recorder says ready. Real processes,
real DDS. Also: clean the Fast DDS shared-memory files a SIGKILLed process leaves (docs/dependency-costs.md)."""

from __future__ import annotations

import fcntl
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rosproc import executable, start, stop
from swarm_run import param_args, start_robots, world_sim_command

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from swarm_tracking.executables import EXECUTABLES  # noqa: E402


def tool(name: str, module: str) -> list[str]:
    """The package's console script once setup.py points it at our module, else `python -m`."""
    if EXECUTABLES.get(name, "").startswith(module + ":"):
        return [executable(name)]
    return [sys.executable, "-m", module]


def record_command() -> list[str]:
    return tool("swarm_record", "swarm_tracking.bag.record_cli")


def replay_command() -> list[str]:
    return tool("swarm_replay", "swarm_tracking.bag.player")


def wait_for_line(proc: subprocess.Popen, text: str, timeout: float) -> str:
    """Read proc's stdout (raw fd, so a later communicate() gets the rest) until a line contains
    text; return what was read."""
    fd = proc.stdout.fileno()
    got = b""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            got += chunk
            if text.encode() in got:
                return got.decode()
        elif proc.poll() is not None:
            break
    raise AssertionError(f"no {text!r} within {timeout} s (rc {proc.poll()}): {got.decode()[-2000:]}")


@dataclass
class Run:
    bag: Path
    summary: dict
    recorder_out: str
    recorder_err: str
    recorder_rc: int | None
    robot_logs: list = field(default_factory=list)
    world_rc: int | None = None


def record_run(
    tmp_path: Path,
    env: dict,
    robots: int,
    duration: float,
    record_args: list[str] | None = None,
    world_params: list[str] | None = None,
    kill_recorder_after: float | None = None,
    timeout: float = 240.0,
    existing_files: dict[str, str] | None = None,
    kill_signal: int = signal.SIGKILL,
) -> Run:
    """A lockstep run of ``duration`` simulated s, recorded into tmp_path/bag. With
    ``kill_recorder_after`` the recorder gets ``kill_signal`` (SIGKILL, or SIGINT: Ctrl-C mid-run)
    that many wall s after it said ready, and the run goes on without it until the recorder has
    ended; then world_sim gets SIGINT (it writes its summary of the ticks done and exits 130), so a
    test of a recorder stopped mid-run passes a ``duration`` that the world cannot reach first and
    checks ``world_rc == 130``: the world was still ticking when the recorder was done.
    ``existing_files`` (relative path -> text) are written into the bag directory first, as
    swarm_launch does (scenario.yaml, launch.json, logs/...)."""
    bag = tmp_path / "bag"
    for rel, text in (existing_files or {}).items():
        (bag / rel).parent.mkdir(parents=True, exist_ok=True)
        (bag / rel).write_text(text)
    summary_path = tmp_path / "summary.json"
    shm_before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    recorder = start([*record_command(), "--output", str(bag), "--robots", str(robots), *(record_args or [])], env=env)
    robot_procs = start_robots(robots, env)
    own = param_args(f"duration:={duration}", "start_gate:=/recorder/ready", "print_summary:=false")
    world_extra = [*own, *(world_params or [])]
    world = start(world_sim_command(robots, summary_path, world_extra, startup_timeout=90.0), env=env)
    recorder_out, recorder_err, recorder_rc, early = "", "", None, ""
    try:
        early = wait_for_line(recorder, "recorder: ready", 120.0)
        if kill_recorder_after is not None:
            time.sleep(kill_recorder_after)
            recorder.send_signal(kill_signal)
            out, recorder_err = recorder.communicate(timeout=30)
            recorder_out = early + out
            recorder_rc = recorder.returncode
            if kill_signal == signal.SIGKILL:
                clean_fastdds_shm(keep=shm_before)
            _, world_err = stop(world, timeout=60.0)
            assert world.returncode in (0, 130), world_err[-3000:]
        else:
            try:
                world.communicate(timeout=timeout)
            except subprocess.TimeoutExpired as exc:
                stop(world)
                raise AssertionError(f"world_sim did not finish in {timeout} s") from exc
            assert world.returncode == 0, world.stderr.read() if world.stderr else ""
    finally:
        if kill_recorder_after is None:
            time.sleep(0.3)  # the last messages reach the recorder
            recorder_out, recorder_err = stop(recorder, timeout=15.0)
            recorder_out = early + recorder_out
            recorder_rc = recorder.returncode
        robot_logs = [stop(p) for p in robot_procs]
        stop(world)
    summary = json.loads(summary_path.read_text())
    return Run(bag, summary, recorder_out, recorder_err, recorder_rc, [e for _, e in robot_logs], world.returncode)


def clean_fastdds_shm(keep: set[str] = frozenset(), shm: Path = Path("/dev/shm")) -> list[str]:
    """Remove Fast DDS shared-memory segments that no live process holds: a segment's ``_el``
    file is flock(2)-locked by its owner while it lives, so a lock we can take means
    its owner is dead. Removes the segment, its lock file and its semaphores; never a file named
    in ``keep`` (what existed before our processes started: other runs' files)."""
    removed = []
    for lock_file in shm.glob("fastrtps_*_el"):
        if lock_file.name in keep:
            continue
        try:
            fd = os.open(lock_file, os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # Fast DDS's RobustExclusiveLock is flock(2)
        except OSError:
            continue  # held: alive
        finally:
            os.close(fd)
        segment = lock_file.name[: -len("_el")]
        for path in [lock_file, shm / segment, *shm.glob(f"sem.{segment}*")]:
            try:
                path.unlink()
                removed.append(path.name)
            except FileNotFoundError:
                pass
    return removed
