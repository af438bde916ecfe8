"""Child processes of swarm_launch: start each in its own process group with its output in a
log file, notice when one dies, and stop them all so that none survives the launcher.

A child is forked from the launcher's imported code or exec'd (``--spawn``, launcher/spawn.py).
Each child is a session leader (``start_new_session``), so a terminal's Ctrl-C reaches only the
launcher, which then stops the children in order (the recorder last, so it sees every message).
A child also asks the kernel for SIGTERM should the launcher itself die without cleaning up
(``PR_SET_PDEATHSIG``), so not even ``kill -9`` of the launcher leaves orphans running.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarm_tracking.launcher.plan import ChildSpec
from swarm_tracking.launcher.spawn import ForkedProcess, entry_point, fork_blockers, fork_child
from swarm_tracking.ros.transport import apply_dds_defaults

_PR_SET_PDEATHSIG = 1

#: stop_children: a child that used at least this share of a core over the last window is still
#: working. An idle rclpy process (100 subscriptions, its DDS threads) used 0.1 % (measured). A
#: busy one gets about 2 cores / runnable processes, less under nice (at load 43 a nice-5 process
#: gets ~1.5 % by the scheduler's weights): with 3 % a 50-robot run's recorder was SIGKILLed with
#: its bag unfinished, so 0.5 %.
BUSY_SHARE = 0.005
BUSY_WINDOW = 2.0


def process_resources(pid: int) -> dict:
    """CPU seconds (user + system), peak resident memory (MB) and, where the kernel has it, the
    proportional set size now (``pss_mb``) of a live process, from /proc; {} when it is gone or
    not on Linux. (The report's "CPU and memory per robot": once a child is
    reaped nothing is left to read, so the launcher samples each child just before stopping it.)"""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        cpu = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime
        hwm = next(
            int(line.split()[1])
            for line in Path(f"/proc/{pid}/status").read_text().splitlines()
            if line.startswith("VmHWM:")
        )
        found = {"cpu_seconds": round(cpu, 3), "max_rss_mb": round(hwm / 1024, 1)}
    except (OSError, StopIteration, ValueError, IndexError):
        return {}
    try:  # the pages it shares (a forked child with the launcher) counted once between the sharers
        found["pss_mb"] = round(
            next(
                int(line.split()[1])
                for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()
                if line.startswith("Pss:")
            )
            / 1024,
            1,
        )
    except (OSError, StopIteration, ValueError, IndexError):
        pass
    return found


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass  # not Linux: the launcher's own cleanup still stops the children


@dataclass
class Child:
    spec: ChildSpec
    proc: subprocess.Popen | ForkedProcess
    log_path: Path
    started: float
    resources: dict = field(default_factory=dict)  # cpu_seconds, max_rss_mb: measured just before the stop
    spawn: str = "exec"  # how it was started: fork (launcher/spawn.py) or exec
    spawn_note: str | None = None  # why a child asked to fork was exec'd

    @property
    def name(self) -> str:
        return self.spec.name

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


#: execs argv[1:] after asking for SIGTERM when the parent dies: the ``preexec_fn`` of a child
#: started while the launcher's DDS threads run (a robot added mid-run), since a preexec_fn is
#: not safe in a process with threads (it may deadlock between fork and exec)
_EXEC_WITH_PDEATHSIG = (
    "import ctypes, os, signal, sys\n"
    "try:\n    ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)\nexcept OSError:\n    pass\n"
    "os.execvp(sys.argv[1], sys.argv[1:])"
)


def start_child(spec: ChildSpec, log_dir: Path, env: dict, threads_running: bool = False, spawn: str = "exec") -> Child:
    """Start one child; its environment gets the project's DDS defaults (the Fast DDS profile)
    where ``env`` does not choose its own. ``threads_running``: the launcher already runs rclpy
    (a child started mid-run): the parent-death signal is then set by a small exec wrapper.
    ``spawn="fork"``: fork it from the launcher's imported code (launcher/spawn.py) when it is one
    of our executables and the launcher has no other thread; else (and always for ``"exec"``, or
    with ``threads_running``) subprocess.Popen. Child.spawn says which it got, Child.spawn_note why
    not fork."""
    env = apply_dds_defaults(dict(env))
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / (spec.name.replace("/", "__").replace("..", "-") + ".log")
    note = None
    if spawn == "fork":
        if threads_running:
            note = "started mid-run, beside the launcher's rclpy threads"
        elif entry_point(spec) is None:
            note = "not one of our executables"
        else:
            note = fork_blockers()
            # other threads: a preexec_fn is no safer than a fork then; the wrapper sets PDEATHSIG
            threads_running = note is not None
    with open(log_path, "w") as log:
        log.write("$ " + " ".join(spec.argv) + "\n")
        log.flush()
        proc: subprocess.Popen | ForkedProcess
        if spawn == "fork" and note is None:
            proc = fork_child(spec, log, env)
        else:
            argv = [sys.executable, "-c", _EXEC_WITH_PDEATHSIG, *spec.argv] if threads_running else spec.argv
            proc = subprocess.Popen(
                argv,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=None if threads_running else _die_with_parent,
            )
    used = "fork" if isinstance(proc, ForkedProcess) else "exec"
    return Child(spec, proc, log_path, time.monotonic(), spawn=used, spawn_note=note if spawn == "fork" else None)


def _cpu_seconds(child: Child) -> float | None:
    return process_resources(child.proc.pid).get("cpu_seconds")


def stop_children(
    children: list[Child],
    grace: float = 5.0,
    term_grace: float = 3.0,
    busy_max: float = 0.0,
    busy_share: float = BUSY_SHARE,
    busy_window: float = BUSY_WINDOW,
) -> None:
    """SIGINT to each child's group, then SIGTERM after ``grace`` s, then SIGKILL; returns when
    every group member has exited (the process groups are reaped, not just the leaders).

    ``busy_max`` > ``grace``: a child still working when ``grace`` ends (its CPU time grew by at
    least ``busy_share`` of a core since the SIGINT: a recorder writing out a large swarm's bag)
    keeps its SIGTERM away, ``busy_window`` s at a time while it stays that busy, until
    ``busy_max`` s after the SIGINT. A hung child uses no CPU and gets SIGTERM at ``grace`` as
    before; so the stop scales with the work left, not with a fixed guess (issue 9: at 50 robots
    a fixed 20 s killed the recorder before it finalised its bag)."""
    for child in children:
        if child.alive():
            child.signal_group(signal.SIGINT)
    started = time.monotonic()
    deadline = started + grace
    # CPU seconds of each child at the start of the current window (the SIGINT, then each extension)
    window = {id(c): (started, _cpu_seconds(c)) for c in children} if busy_max > grace else {}

    def busy(child: Child, now: float) -> bool:
        at, cpu0 = window.get(id(child), (now, None))
        cpu = _cpu_seconds(child)
        window[id(child)] = (now, cpu)
        return cpu is not None and cpu0 is not None and now > at and cpu - cpu0 >= busy_share * (now - at)

    while any(c.alive() for c in children):
        now = time.monotonic()
        if now >= deadline:
            working = [busy(c, now) for c in children if c.alive()]  # every window restarts now
            if not (any(working) and now < started + busy_max):
                break
            deadline = min(now + busy_window, started + busy_max)
        time.sleep(0.05)
    for child in children:
        if child.alive():
            child.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + term_grace
    while time.monotonic() < deadline and any(c.alive() for c in children):
        time.sleep(0.05)
    for child in children:
        if child.alive():
            child.signal_group(signal.SIGKILL)
    for child in children:
        try:
            child.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass
        child.signal_group(signal.SIGKILL)  # stragglers of the group (grandchildren), if any
