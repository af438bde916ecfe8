"""The Fast DDS transport profile shipped with the package (issue 9): every process of the project
uses it unless the user chose their own, and Fast DDS really runs with its 16 MiB shared-memory
segment (measured on the segment files a real rclpy process maps from /dev/shm)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from swarm_tracking.ros.transport import FASTDDS_PROFILE, apply_dds_defaults

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_the_profile_has_a_16_mib_segment_and_udp_on_loopback_only():
    root = ET.parse(FASTDDS_PROFILE).getroot()
    kinds = {d.findtext(f"{NS}type"): d for d in root.iter(f"{NS}transport_descriptor")}
    assert set(kinds) == {"SHM", "UDPv4"}
    assert int(kinds["SHM"].findtext(f"{NS}segment_size")) == 16 * 1024 * 1024
    assert [a.text for a in kinds["UDPv4"].iter(f"{NS}address")] == ["127.0.0.1"]
    participant = root.find(f"{NS}participant")
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext(f"{NS}rtps/{NS}useBuiltinTransports") == "false"


def test_defaults_fill_only_what_the_user_left_unset():
    env = apply_dds_defaults({})
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTRTPS_DEFAULT_PROFILES_FILE": str(FASTDDS_PROFILE)}
    mine = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my.xml"}
    assert apply_dds_defaults(dict(mine)) == mine
    # robots on several hosts: no loopback-only profile behind the user's back
    assert apply_dds_defaults({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"
    }
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in apply_dds_defaults({"FASTDDS_DEFAULT_PROFILES_FILE": "/x.xml"})


def test_the_launcher_gives_its_children_the_profile(tmp_path):
    from swarm_tracking.launcher.children import start_child
    from swarm_tracking.launcher.plan import ChildSpec

    show = "import os; print(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'])"
    spec = ChildSpec("printenv", [sys.executable, "-c", show], "robot")
    env = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    child = start_child(spec, tmp_path, env)
    child.proc.wait(timeout=60)
    assert child.log_path.read_text().splitlines()[-1] == str(FASTDDS_PROFILE)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = "/elsewhere.xml"
    child = start_child(ChildSpec("printenv2", spec.argv, "robot"), tmp_path, env)
    child.proc.wait(timeout=60)
    assert child.log_path.read_text().splitlines()[-1] == "/elsewhere.xml"


NODE_SCRIPT = """
import faulthandler, signal, time, rclpy
faulthandler.register(signal.SIGUSR1, all_threads=True)  # the stacks, should it not stop (below)
# a pytest worker can hand its children SIGINT blocked or ignored (the CI slow tier did: this probe
# slept on through SIGINT, its stack showed); the probe is about the segment, so it takes SIGINT anew
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
signal.signal(signal.SIGINT, signal.default_int_handler)
import swarm_tracking
from swarm_tracking.ros.runtime import ProcessRuntime
with ProcessRuntime() as rt:
    node = rt.add(rclpy.create_node("segment_probe"))
    print("ready", flush=True)
    time.sleep(30)
"""


def mapped_segment_sizes(pid: int) -> list[int]:
    """Sizes of the Fast DDS shared-memory segments (/dev/shm/fastrtps_*) that pid maps."""
    sizes = {}
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        path = line.split()[-1]
        if path.startswith("/dev/shm/fastrtps_") and "_el" not in path and not path.endswith("port"):
            try:
                sizes[path] = os.stat(path).st_size
            except OSError:
                pass
    return sorted(sizes.values())


def segment_sizes_of_a_process(env: dict) -> list[int]:
    proc = subprocess.Popen(
        [sys.executable, "-c", NODE_SCRIPT],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        return mapped_segment_sizes(proc.pid)
    finally:
        os.killpg(proc.pid, 2)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            # The slow tier in CI saw this probe outlive SIGINT by 20 s (asleep in time.sleep: the
            # signal never reached it). This test is about the segment, so a probe that still does
            # is killed and its stacks reported (as a warning in the summary).
            os.kill(proc.pid, signal.SIGUSR1)
            time.sleep(2.0)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            stacks = proc.stderr.read()[-6000:]
            warnings.warn(f"the probe outlived SIGINT by 20 s; its threads:\n{stacks}", stacklevel=2)


@pytest.mark.skipif(not Path("/dev/shm").is_dir(), reason="Fast DDS shared memory lives in /dev/shm on Linux")
def test_a_process_runs_fast_dds_with_the_profile_unless_the_user_set_one(ros_env, tmp_path):
    env = {k: v for k, v in ros_env.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    ours = segment_sizes_of_a_process(env)
    assert ours and max(ours) >= 16 * 1024 * 1024, ours
    own = tmp_path / "own.xml"
    own.write_text(FASTDDS_PROFILE.read_text().replace("16777216", "2097152"))
    theirs = segment_sizes_of_a_process({**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(own)})
    assert theirs and 2 * 1024 * 1024 <= max(theirs) < 16 * 1024 * 1024, theirs
