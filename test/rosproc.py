"""Helpers for tests that run real processes: start an executable of the package, stop it and
everything it started, read what it printed; and spin an executor of in-process nodes until a
condition holds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

BIN = Path(sys.executable).parent


def executable(name: str) -> str:
    path = BIN / name
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run scripts/setup (pip install -e .) first")
    return str(path)


def start(args: list[str], env: dict | None = None, **kwargs) -> subprocess.Popen:
    """Start a process in its own session, so stop() can end its whole group."""
    env = dict(env or os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    return subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs
    )


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> tuple[str, str]:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.communicate()


def spin_until(executor, condition: Callable[[], object], timeout: float = 10.0, step: float = 0.05) -> None:
    """Spin ``executor`` (``spin_once`` of ``step`` s at a time) until ``condition()`` is true;
    fail the test after ``timeout`` wall s."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        executor.spin_once(timeout_sec=step)
