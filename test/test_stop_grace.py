"""swarm_launch's stop of a child (swarm_tracking/launcher/children.py stop_children, issue 9):
a child still busy after SIGINT (a recorder finalising a large swarm's bag) is given more time
than the grace while it works, up to ``busy_max``; a hung child still gets SIGTERM at the grace.
Real child processes; the times are generous lower bounds, never upper bounds on speed."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from swarm_tracking.launcher.children import start_child, stop_children
from swarm_tracking.launcher.plan import ChildSpec

#: on SIGINT: burn CPU for BUSY_S seconds of its own CPU time (a recorder writing out its bag),
#: write "done", exit 0; SIGTERM: exit 143 at once
BUSY_CHILD = """
import signal, sys, time
busy = float(sys.argv[1])
stop = []
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
print("ready", flush=True)
while not stop:
    time.sleep(0.01)
start = time.process_time()
x = 0
while time.process_time() - start < busy:
    x += 1
open(sys.argv[2], "w").write("done")
sys.exit(0)
"""

#: on SIGINT: nothing (hung); SIGTERM's default ends it
HUNG_CHILD = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print("ready", flush=True)
while True:
    time.sleep(0.5)
"""


def start(tmp_path: Path, name: str, code: str, *args: str):
    spec = ChildSpec(name=name, role="recorder", argv=[sys.executable, "-c", code, *args])
    child = start_child(spec, tmp_path / "logs", env={})
    deadline = time.monotonic() + 60
    while "ready" not in child.log_path.read_text().splitlines():  # its output, not its code
        assert child.alive() and time.monotonic() < deadline, child.log_tail()
        time.sleep(0.05)
    return child


def test_a_busy_child_outlives_the_grace_and_exits_by_itself(tmp_path):
    done = tmp_path / "done"
    child = start(tmp_path, "busy", BUSY_CHILD, "4.0", str(done))
    started = time.monotonic()
    stop_children([child], grace=1.0, term_grace=1.0, busy_max=300.0)
    assert done.read_text() == "done", child.log_tail()
    assert child.proc.returncode == 0  # not SIGTERMed after 1 s: it was working
    assert time.monotonic() - started >= 4.0


def test_without_busy_max_the_grace_is_fixed(tmp_path):
    done = tmp_path / "done"
    child = start(tmp_path, "busy_fixed", BUSY_CHILD, "30.0", str(done))
    stop_children([child], grace=1.0, term_grace=1.0)
    assert not done.exists()
    assert child.proc.returncode != 0


def test_a_hung_child_gets_sigterm_at_the_grace(tmp_path):
    child = start(tmp_path, "hung", HUNG_CHILD)
    started = time.monotonic()
    stop_children([child], grace=1.0, term_grace=5.0, busy_max=300.0)
    assert child.proc.returncode == -15  # SIGTERM, well before busy_max
    assert time.monotonic() - started < 120.0


def test_busy_max_bounds_the_wait(tmp_path):
    done = tmp_path / "done"
    child = start(tmp_path, "busy_capped", BUSY_CHILD, "600.0", str(done))
    started = time.monotonic()
    stop_children([child], grace=1.0, term_grace=1.0, busy_max=5.0)
    assert not done.exists() and child.proc.returncode != 0
    assert 5.0 <= time.monotonic() - started < 120.0
