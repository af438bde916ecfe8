"""Starting a child of swarm_launch by ``fork`` from a launcher that has already imported the
child's code (``swarm_launch --spawn fork``, the default on Linux; issue 9).

An exec'd child (``--spawn exec``, subprocess.Popen) starts a fresh Python, whose venv ``.pth``
hook re-executes it once, and imports rclpy, numpy, scipy, filterpy, OpenCV and torch again:
about 4 s of CPU per robot process before ``rclpy.init`` (measured on the 2-core machine), 30 s
for a 7-robot run. The launcher imports those modules once (:func:`preload`), while it is still
single-threaded (before its own ``rclpy.init``: no DDS participant, no executor), and forks
each child from that state, which the kernel shares copy-on-write.

The forked child then becomes what an exec'd one would be (:func:`_become_child`): its own
session (``start_new_session``), SIGTERM when the launcher dies (``PR_SET_PDEATHSIG``), stdin
from /dev/null, fd 1 and 2 on its log file with fresh ``sys.stdout`` / ``sys.stderr`` on them
(unbuffered, as ``PYTHONUNBUFFERED=1`` gives), the child environment as ``os.environ``, Python's
start-up signal handlers, ``sys.argv`` as the console script would see it, a short process name
(``PR_SET_NAME``, what ps/top show); it runs the executable's entry point and ends with
``os._exit`` (its ``atexit`` handlers run first; ``SystemExit`` codes as Python's own exit
gives them, a traceback into the log).

fork is only safe in a process with one thread: :func:`fork_blockers` checks that, and the
launcher execs instead (and says why) when it does not hold; a child started mid-run (an
``add`` fault, while the launcher's rclpy threads run) and any command that is not one of our
executables are always exec'd.

The child runs the launcher's own copy of the package (the modules it imported), not whatever
script ``argv[0]`` names; the command line recorded in the log and launch.json is still the
one ``--spawn exec`` would run.
"""

from __future__ import annotations

import atexit
import ctypes
import gc
import importlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

from swarm_tracking.executables import EXECUTABLES
from swarm_tracking.launcher.plan import ROBOT_NODES, ChildSpec

SPAWN_METHODS = ("fork", "exec")

_PR_SET_PDEATHSIG = 1
_PR_SET_NAME = 15

#: modules an executable imports only once it runs (not at its module's import): the robot host
#: imports its eight node modules in node_classes(), the estimator torch with the NEKF
#: (estimator_tick.make_filter)
LATER_IMPORTS: dict[str, tuple[str, ...]] = {
    "robot": (*(EXECUTABLES[n].split(":")[0] for n in ROBOT_NODES), "swarm_tracking.core.nekf"),
    "nekf_estimator": ("swarm_tracking.core.nekf",),
}


def default_spawn() -> str:
    """``$SWARM_SPAWN`` (fork or exec) if set, as SWARM_EXECUTOR chooses the executor (ros/runtime.py),
    so that a whole test suite can run either way; else fork on Linux (what the fork path needs
    of the kernel: /proc, prctl), exec elsewhere."""
    chosen = os.environ.get("SWARM_SPAWN", "")
    if chosen in SPAWN_METHODS:
        return chosen
    return "fork" if sys.platform.startswith("linux") else "exec"


def entry_point(spec: ChildSpec) -> tuple[str, list[str]] | None:
    """("module:function", the child's sys.argv) of a spec that starts one of our executables
    the way plan.executable_argv writes it; None for any other command (it is exec'd)."""
    name = spec.executable
    if name not in EXECUTABLES or not spec.argv:
        return None
    argv = spec.argv
    if len(argv) >= 3 and argv[0] == sys.executable and argv[1] == "-c":
        return EXECUTABLES[name], [name, *argv[3:]]  # the -c code sets sys.argv[0] to the name
    if Path(argv[0]).name == name:  # the console script: sys.argv is its command line
        return EXECUTABLES[name], list(argv)
    return None


def preload(specs: list[ChildSpec]) -> dict[str, str]:
    """Import what the children of ``specs`` run, in the launcher, before it starts any
    thread; {executable: why not} for those whose import failed (they are exec'd, and their
    own log then shows the error)."""
    failed: dict[str, str] = {}
    for name in dict.fromkeys(s.executable for s in specs if entry_point(s) is not None):
        assert name is not None
        try:
            for module in (EXECUTABLES[name].split(":")[0], *LATER_IMPORTS.get(name, ())):
                importlib.import_module(module)
        except Exception as err:  # noqa: BLE001 - any import error: that child is exec'd
            failed[name] = f"{type(err).__name__}: {err}"
    return failed


def _tids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _loaded(predicate) -> list[str]:
    """Paths of the shared libraries mapped into this process whose file name passes ``predicate``."""
    try:
        paths = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines() if "/" in line}
    except OSError:
        return []
    return sorted(p for p in paths if ".so" in p and predicate(Path(p).name))


def _stop_blas_pools() -> None:
    """Join the worker threads of every OpenBLAS loaded (numpy's, scipy's and OpenCV's each start
    one per extra core at import): OpenBLAS's own pre-fork handler (``blas_thread_shutdown_``,
    which it registers with pthread_atfork), called before the thread count is checked. Each
    pool comes back by itself at the next BLAS call that wants it, in the launcher or a child."""
    for path in _loaded(lambda name: "openblas" in name):
        try:
            ctypes.CDLL(path).blas_thread_shutdown_()
        except (OSError, AttributeError):
            pass


def _lttng():
    """LTTng-UST (which the ROS wheels' tracetools load with rclpy), with its fork protocol
    (``ust_before_fork`` / ``ust_after_fork_parent`` / ``ust_after_fork_child``, what its
    liblttng-ust-fork.so wraps fork with), or None."""
    for path in _loaded(lambda name: name.startswith("liblttng-ust") and "tracepoint" not in name):
        try:
            lib = ctypes.CDLL(path)
            if all(hasattr(lib, f) for f in ("ust_before_fork", "ust_after_fork_parent", "ust_after_fork_child")):
                return lib
        except OSError:
            pass
    return None


def _parked_lttng_listeners() -> set[int]:
    """Threads blocked in futex(2) on an LTTng-UST session-daemon wait page
    (/dev/shm/lttng-ust-wait-*): its two listener threads, idle while no session daemon runs.
    They start at ``import rclpy`` and nothing stops them; LTTng's fork protocol (which
    :func:`fork_child` follows) makes a fork beside them safe, as liblttng-ust-fork does."""
    pages = []
    for line in _read("/proc/self/maps").splitlines():
        if "lttng-ust-wait" in line:
            low, high = (int(x, 16) for x in line.split()[0].split("-"))
            pages.append((low, high))
    parked = set()
    for tid in _tids():
        call = _read(f"/proc/self/task/{tid}/syscall").split()
        if len(call) > 1 and call[0] == "202" and any(low <= int(call[1], 16) < high for low, high in pages):
            parked.add(tid)  # 202: futex, its first argument the address waited on
    return parked


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except (OSError, ValueError):
        return ""


def fork_blockers(attempts: int = 20) -> str | None:
    """Why this process must not fork now (another thread would be copied half-way through
    whatever it was doing: a lock it holds stays held in the child), or None.

    Fork needs one Python thread and one native thread (/proc/self/task), after OpenBLAS's pools
    are joined (:func:`_stop_blas_pools`). The one exception is LTTng-UST's listener threads
    parked on their wait page (:func:`_parked_lttng_listeners`), which rclpy's import starts and
    which LTTng's own fork protocol covers; one that is not parked is retried for up to
    ``attempts`` x 50 ms (it wakes every few seconds to look for a session daemon)."""
    if not hasattr(os, "fork"):
        return "os.fork is not available"
    if threading.active_count() != 1:
        names = ", ".join(t.name for t in threading.enumerate() if t is not threading.main_thread())
        return f"{threading.active_count()} Python threads in the launcher ({names})"
    _stop_blas_pools()
    lttng = _lttng() is not None
    others: set[int] = set()
    for _ in range(max(1, attempts)):
        others = set(_tids()) - {os.getpid()}
        if not others or (lttng and others <= _parked_lttng_listeners()):
            return None
        if not lttng:
            break
        time.sleep(0.05)
    return (
        f"{len(others) + 1} native threads in the launcher (tids {sorted(others)}), not only LTTng's parked listeners"
    )


def _libc():
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def _process_name(spec: ChildSpec) -> bytes:
    """At most 15 bytes (the kernel's comm): robot_3, r3/camera, r0..2, world_sim, recorder."""
    name = spec.name if spec.name.count("/") == 0 else spec.name.replace("robot_", "r")
    return name.encode()[:15]


class ForkedProcess:
    """What the launcher keeps of a forked child: the part of subprocess.Popen that Child,
    stop_children and process_resources use (pid, returncode, poll, wait, send_signal)."""

    def __init__(self, pid: int, args: list[str]):
        self.pid, self.args = pid, args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: as Popen does
                self.returncode = 0
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if timeout is None:
            while self.returncode is None:
                try:
                    _, status = os.waitpid(self.pid, 0)
                    self.returncode = os.waitstatus_to_exitcode(status)
                except ChildProcessError:
                    self.returncode = 0
            return self.returncode
        deadline = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.01)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork_child(spec: ChildSpec, log, env: dict) -> ForkedProcess:
    """Fork ``spec``'s child with its output into the open file ``log``; the caller checked
    :func:`fork_blockers` and :func:`entry_point`."""
    entry = entry_point(spec)
    assert entry is not None
    sys.stdout.flush()
    sys.stderr.flush()
    log.flush()
    libc = _libc()
    if libc is not None:
        libc.fflush(None)  # C stdio buffers too: nothing the launcher wrote is written twice
    gc.freeze()  # the launcher's objects stay out of the children's collections: fewer copied pages
    parent = os.getpid()
    lttng = _lttng()
    sigset = ctypes.create_string_buffer(256)  # a sigset_t (128 bytes on Linux) for LTTng's fork protocol
    # no signal reaches the child before it has dropped the launcher's handlers (_become_child)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, signal.valid_signals())
    if lttng is not None:
        lttng.ust_before_fork(sigset)
    try:
        pid = os.fork()
    except BaseException:
        if lttng is not None:
            lttng.ust_after_fork_parent(sigset)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        raise
    if pid == 0:  # the child: never returns
        code = 1
        try:
            _close_inherited_fds(keep=log.fileno())
            if lttng is not None:
                lttng.ust_after_fork_child(sigset)  # its listener threads anew, as an exec'd child has
            code = _become_child(spec, entry, log.fileno(), env, parent, libc, mask)
        finally:
            os._exit(code)
    if lttng is not None:
        lttng.ust_after_fork_parent(sigset)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    return ForkedProcess(pid, spec.argv)


def _close_inherited_fds(keep: int) -> None:
    """Close the descriptors above 2 that an exec would keep (no FD_CLOEXEC): those the launcher
    inherited from whoever started it (a test's or a shell's pipes), which subprocess's
    ``close_fds`` keeps out of an exec'd child; one left open in a long-lived child would keep
    its reader waiting for EOF. The ones with FD_CLOEXEC (Python opens every file so, PEP 446)
    belong to the launcher's imported libraries and objects, which the child shares: closed
    under them, a number reused later could be closed twice."""
    import fcntl

    try:
        fds = [int(fd) for fd in os.listdir("/proc/self/fd")]
    except OSError:
        return
    for fd in fds:
        if fd > 2 and fd != keep:
            try:
                if not fcntl.fcntl(fd, fcntl.F_GETFD) & fcntl.FD_CLOEXEC:
                    os.close(fd)
            except OSError:
                pass  # the directory's own descriptor, gone already


def _become_child(
    spec: ChildSpec, entry: tuple[str, list[str]], log_fd: int, env: dict, parent: int, libc, mask
) -> int:
    """In the forked child: become the process an exec'd child would be, run the entry point,
    return the exit status. Signals are blocked until the launcher's handlers are gone, then
    ``mask`` (the launcher's own) is restored."""
    os.setsid()
    if libc is not None:
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        libc.prctl(_PR_SET_NAME, ctypes.c_char_p(_process_name(spec)))
    if os.getppid() != parent:  # the launcher died before PR_SET_PDEATHSIG took hold
        return 1
    # Python's start-up dispositions: the launcher's own handlers go, SIGINT raises KeyboardInterrupt
    for sig in signal.valid_signals():
        handler = signal.getsignal(sig)
        if callable(handler) and handler is not signal.default_int_handler:
            signal.signal(sig, signal.SIG_DFL)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.set_wakeup_fd(-1)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    os.dup2(log_fd, 1)
    os.dup2(log_fd, 2)
    os.close(log_fd)
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the process's stdin until it ends
    # unbuffered, as PYTHONUNBUFFERED=1 gives an exec'd child: a crash loses nothing
    sys.stdout = io.TextIOWrapper(open(1, "wb", buffering=0, closefd=False), write_through=True)  # noqa: SIM115
    sys.stderr = io.TextIOWrapper(
        open(2, "wb", buffering=0, closefd=False),  # noqa: SIM115
        errors="backslashreplace",
        write_through=True,
    )
    sys.__stdin__, sys.__stdout__, sys.__stderr__ = sys.stdin, sys.stdout, sys.stderr  # type: ignore[misc]
    os.environ.clear()
    os.environ.update(env)
    target, sys.argv = entry
    sys.orig_argv = [sys.executable, *sys.argv]
    gc.enable()
    try:
        module, function = target.split(":")
        result = getattr(importlib.import_module(module), function)()
        code = _exit_code(result)  # the console script: sys.exit(main())
    except SystemExit as stop:
        code = _exit_code(stop.code)
    except KeyboardInterrupt:
        traceback.print_exc()
        code = 128 + signal.SIGINT  # what the shell shows for Python's own exit on Ctrl-C
        _flush()
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        atexit._run_exitfuncs()
        os.kill(os.getpid(), signal.SIGINT)  # Python's own exit: killed by SIGINT
    except BaseException:  # noqa: BLE001 - any error: its traceback in the log, status 1
        traceback.print_exc()
        code = 1
    atexit._run_exitfuncs()
    _flush()
    return code


def _exit_code(value) -> int:
    """sys.exit's argument as the process's status (None 0, an int itself, else printed, 1)."""
    if value is None:
        return 0
    if isinstance(value, int):
        return value & 0xFF
    print(value, file=sys.stderr)
    return 1


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
