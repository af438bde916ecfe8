"""Robots on several hosts (issue 11 item 5): world_sim on one "host" and the robots on two others,
each host a network namespace on a private 10.77.0.0/24 behind a bridge (test/netns.py), talking
over DDS only, the same graph as on one machine.

Discovery is limited to that private network: inside the namespaces ROS_AUTOMATIC_DISCOVERY_RANGE
is SUBNET (Fast DDS's multicast discovery, which reaches only the bridge) and each participant
uses a Fast DDS profile with UDPv4 on the namespace's own address and no shared-memory transport
(processes in different network namespaces still share /dev/shm, and Fast DDS would carry the
data through it, past the network). The test proves the data crossed the veth links: the bridge
ports carried at least every camera frame of the robots behind them, and none of the processes
mapped a shared-memory segment.

Lockstep is a pure function of scenario and seed, so the same run on one host (all processes in
the machine's own namespace, LOCALHOST discovery, shared memory) must give the same ground truth:
the same final poses and distances travelled, bit for bit; and the three robots form their lattice.
A second test drops multicast at the bridge: there ROS_STATIC_PEERS joins the hosts, SUBNET alone does not.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from bag_run import clean_fastdds_shm
from netns import PrivateNetwork, fastdds_udp_only_profile, remove_stale_namespaces, shm_mappings, unavailable_reason
from rosproc import executable, start, stop
from swarm_run import param_args, world_sim_command

from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World
from swarm_tracking.report.metrics import CONVERGENCE_THRESHOLD, lattice_errors

pytestmark = [pytest.mark.timeout(600)]

SEED = 3
#: simulated s: the triangle (seed 3, no targets) is within 2.4 % of d_u at 3 s and within 1 % from 4 s on
#: (test_swarm_e2e's TRIANGLE_DURATION), so at 5 s its lattice error is below the 0.05 asserted below; the
#: traffic checks count per tick (every tick's frames crossed the veths), so they need no length of their own.
#: It was 10 s: twice the ticking of both swarms for the same verdict.
DURATION = 5.0
#: host role -> the robot namespaces one `robot` process on it hosts; world_sim runs on "w"
ROBOT_HOSTS = {"a": ["/robot_0", "/robot_1"], "b": ["/robot_2"]}
ROBOTS = sum(len(v) for v in ROBOT_HOSTS.values())


class Swarm:
    """world_sim on placement["w"] and one `robot` process per entry of ROBOT_HOSTS on its host;
    ``placement`` maps a role to (command prefix, environment). Records the Fast DDS
    shared-memory files each process maps while it runs."""

    def __init__(
        self,
        out_dir: Path,
        placement: dict[str, tuple[list[str], dict]],
        duration: float = DURATION,
        startup_timeout: float = 120.0,
    ):
        out_dir.mkdir(parents=True)
        self.name = out_dir.name
        self.summary_path = out_dir / "summary.json"
        self.procs: dict[str, subprocess.Popen] = {}
        self.shm: dict[str, set[str]] = {role: set() for role in placement}
        for role, namespaces in ROBOT_HOSTS.items():
            prefix, env = placement[role]
            self.procs[role] = start([*prefix, executable("robot"), "--namespace", *namespaces], env=env)
        prefix, env = placement["w"]
        params = param_args(f"duration:={duration}", f"seed:={SEED}", "targets.count:=0", "print_summary:=false")
        self.procs["w"] = start(
            [*prefix, *world_sim_command(ROBOTS, self.summary_path, params, startup_timeout=startup_timeout)], env=env
        )

    def running(self) -> bool:
        for role, p in self.procs.items():
            self.shm[role] |= shm_mappings(p.pid)
        return self.procs["w"].poll() is None

    def stop(self) -> dict:
        """Stop every process; world_sim's summary, with ``shm`` and the processes' ``logs``."""
        logs = {role: stop(p) for role, p in self.procs.items()}
        # segments of ours a killed process left behind (only those: others' runs share /dev/shm)
        ours = {f"{Path(m).name}_el" for maps in self.shm.values() for m in maps}
        clean_fastdds_shm(keep=set(os.listdir("/dev/shm")) - ours)
        assert self.procs["w"].returncode == 0, f"{self.name}: world_sim failed:\n{logs['w'][1][-3000:]}"
        for role, (_, err) in logs.items():
            assert "Traceback" not in err, f"{self.name}: {role}:\n{err[-3000:]}"
        summary = json.loads(self.summary_path.read_text())
        summary["shm"] = self.shm
        summary["logs"] = logs
        return summary


def run_together(
    tmp_path: Path,
    placements: dict[str, dict],
    duration: float = DURATION,
    startup_timeout: float = 120.0,
    timeout: float = 500.0,
) -> dict[str, dict]:
    """Run one swarm per placement at the same time (on a loaded machine that halves the wall
    time; lockstep makes each run's result independent of the other's timing)."""
    swarms = {}
    try:
        for name, placement in placements.items():
            swarms[name] = Swarm(tmp_path / name, placement, duration, startup_timeout)
        deadline = time.monotonic() + timeout
        while any([s.running() for s in swarms.values()]):
            if time.monotonic() > deadline:
                raise AssertionError(f"world_sim did not finish in {timeout} s")
            time.sleep(0.5)
    finally:
        stopped = {}
        for name, s in swarms.items():
            try:
                stopped[name] = s.stop()
            except AssertionError as exc:
                stopped[name] = exc
    for result in stopped.values():
        if isinstance(result, AssertionError):
            raise result
    return stopped


def ground_truth(summary: dict) -> list:
    return [(r["name"], r["final_pose"], r["distance_travelled"], r["commands"]) for r in summary["robots"]]


def private_network(multicast: bool = True):
    reason = unavailable_reason()
    if reason:
        pytest.skip(reason)
    remove_stale_namespaces()
    with PrivateNetwork(["w", *ROBOT_HOSTS], multicast=multicast) as net:
        yield net
    left = set(subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split())
    assert not left & set(net.namespaces()), f"namespaces left behind: {left & set(net.namespaces())}"


@pytest.fixture
def network():
    yield from private_network()


@pytest.fixture
def network_without_multicast():
    yield from private_network(multicast=False)


def host_placement(tmp_path: Path, network: PrivateNetwork, ros_env: dict, static_peers: bool = False) -> dict:
    """Each role on its namespace: SUBNET discovery, the UDP-only profile on its own address, and
    with ``static_peers`` ROS_STATIC_PEERS naming the other hosts."""
    placement = {}
    for role, host in network.hosts.items():
        profile = tmp_path / f"fastdds_{role}.xml"
        profile.write_text(fastdds_udp_only_profile(host.address))
        env = dict(ros_env)
        env.update(
            ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",  # multicast discovery: the private bridge is all it reaches
            FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
        )
        env.pop("ROS_STATIC_PEERS", None)
        if static_peers:
            env["ROS_STATIC_PEERS"] = ";".join(h.address for h in network.hosts.values() if h is not host)
        placement[role] = (host.exec_prefix(), env)
    return placement


def test_world_and_robots_on_three_hosts_match_the_one_host_run(tmp_path, ros_env, network):
    root_links_before = sorted(os.listdir("/sys/class/net"))

    # one host: every process in this machine's namespace, as test_swarm_e2e runs them
    one_host_placement = {role: ([], ros_env) for role in ["w", *ROBOT_HOSTS]}
    # three hosts: world_sim on w, robot_0 and robot_1 on a, robot_2 on b
    placement = host_placement(tmp_path, network, ros_env)
    before = network.port_bytes()
    runs = run_together(tmp_path, {"one_host": one_host_placement, "three_hosts": placement})
    one_host, hosts = runs["one_host"], runs["three_hosts"]
    after = network.port_bytes()

    # the graph really spanned the hosts: each namespace has only lo and its veth, the machine's
    # own namespace gained no interface, and the bridge ports carried the sensor streams
    for role in network.hosts:
        assert network.interfaces(role) == ["lo", "eth0"], network.interfaces(role)
    assert sorted(os.listdir("/sys/class/net")) == root_links_before
    ticks = hosts["ticks"]
    scenario = load_scenario(
        "default", {"seed": SEED, "duration": DURATION, "robots.count": ROBOTS, "targets.count": 0}
    )
    frame_bytes = scenario.camera.width * scenario.camera.height * 3
    carried = {role: {k: after[role][k] - before[role][k] for k in after[role]} for role in after}
    for role, namespaces in ROBOT_HOSTS.items():
        # world_sim -> robots: at least every rgb8 camera frame of the robots on that host
        assert carried[role]["tx_bytes"] >= ticks * len(namespaces) * frame_bytes, carried
        assert carried[role]["rx_packets"] >= ticks, carried  # robots -> world_sim: a command a tick
    assert carried["w"]["rx_bytes"] >= ticks * ROBOTS * frame_bytes, carried
    assert hosts["shm"] == {role: set() for role in placement}, f"a process used shared memory: {hosts['shm']}"
    assert any(one_host["shm"].values()), "the shared-memory check sees nothing even on one host"

    # every tick completed in lockstep, with every robot's command
    for summary in (one_host, hosts):
        assert summary["ticks"] == int(DURATION * scenario.tick_rate)
        assert all(r["commands"] == ticks and r["late_ticks"] == 0 for r in summary["robots"]), summary["robots"]

    # the same ground truth as on one host, bit for bit
    assert ground_truth(hosts) == ground_truth(one_host)
    assert hosts["min_clearance"] == one_host["min_clearance"]

    # and the lattice forms: the triangle's error falls from its start to below the convergence
    # threshold of the report (docs/architecture.md §7)
    d_u, d_max = scenario.swarm.d_u, scenario.ir.d_max
    start_xy = World.from_scenario(scenario).position
    final_xy = np.array([r["final_pose"][:2] for r in hosts["robots"]])
    start_error = np.nanmax(lattice_errors(start_xy, d_u, d_max)[0])
    final_error = np.nanmax(lattice_errors(final_xy, d_u, d_max)[0])
    assert start_error > 0.3 and final_error < CONVERGENCE_THRESHOLD, (start_error, final_error)
    assert hosts["min_clearance"]["robot_robot"] > 0.0
    assert all(sum(r["contacts"].values()) == 0 for r in hosts["robots"])


def test_static_peers_join_the_hosts_where_multicast_does_not_pass(tmp_path, ros_env, network_without_multicast):
    """The README's fallback: on a network that drops multicast (the bridge floods none), SUBNET
    discovery alone finds nobody; ROS_STATIC_PEERS with the other hosts' addresses does."""
    net = network_without_multicast
    duration, ticks = 1.0, 20
    alone = run_together(
        tmp_path / "alone", {"alone": host_placement(tmp_path, net, ros_env)}, duration, startup_timeout=8.0
    )["alone"]
    assert f"only 0 of {ROBOTS} robots connected" in alone["logs"]["w"][1], alone["logs"]["w"][1][-2000:]
    assert all(r["commands"] == 0 for r in alone["robots"])

    before = net.port_bytes()
    peers = run_together(
        tmp_path / "peers", {"peers": host_placement(tmp_path, net, ros_env, static_peers=True)}, duration
    )["peers"]
    after = net.port_bytes()
    assert peers["ticks"] == ticks
    assert all(r["commands"] == ticks and r["late_ticks"] == 0 for r in peers["robots"]), peers["robots"]
    assert peers["shm"] == {role: set() for role in net.hosts}
    assert after["b"]["tx_bytes"] - before["b"]["tx_bytes"] >= ticks * 160 * 120 * 3  # robot_2's frames
