"""Determinism, also under load (issue 11, deliverable 3): two `swarm_launch` runs of the same
scenario and seed, lockstep and recorded, give identical ground truth, though each shares the
machine with other whole swarms (launcher, robots, world_sim, recorder) in other ROS domains, a
different load each time; a different seed gives a different run.

Two witnesses per run: world_sim's own ``ground_truth_sha256`` (summary.json: float64 poses of
every tick) and sha256 digests of the recorded /world/robots and /world/targets messages, read
back from the bag with the ``mcap`` reader (each message's CDR payload, in the order the
recorder wrote them). A realtime pair checks what realtime keeps fixed (README, architecture §4).
Real processes, real DDS, real MCAP.

Five runs in two phases, shared by the tests of this module (:func:`runs`):

- phase 1: the lockstep reference (this domain) and the realtime pair (the two domains above),
  all three at once: the realtime swarms load the reference and each other;
- phase 2: the lockstep repeat (this domain) and the load swarm (the next domain, another seed,
  lockstep) at once; the test checks that the load ran (from its launch to its last tick) beside
  the repeat's ticking.

So the reference and the repeat ran under different loads (two realtime swarms paced to wall
time, against a lockstep swarm running flat out). The realtime pair ran in a phase of its own
before (three phases, five runs); beside the reference it costs no phase: the suite's wall time
fell by that phase (18-60 s of 2 loaded cores, more under load).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosproc import executable

# each run is 3 robots x 4 simulated s (80 ticks): 0.5-2 wall minutes on a loaded 2-core machine
pytestmark = [pytest.mark.timeout(1500)]

#: 4 simulated s (80 ticks) a run: the verdict is per tick (world_sim's digest and the bag's hash cover every
#: tick's poses, and any tick whose commands depended on timing would change every later one), the robots move
#: from the first tick on (seed 7's lattice forms in the first seconds), and the load overlaps the repeat's
#: ticking (asserted below). The runs were 8 s (160 ticks) before: twice the CPU of the ticking, and the
#: realtime pair twice the wall, for no tick of another kind.
ROBOTS, DURATION, SEED, OTHER_SEED = 3, 4.0, 7, 8
TICKS = int(round(DURATION * 20))
# the load swarm starts first and runs four times as long, so that it still runs through the whole of
# the repeat's ticking when the repeat's start-up is the slower (CI: with equal durations the load
# once finished after overlapping 3.4 s of the repeat's 9.7 s; on 2026-12-23's fast hosts, at twice as long,
# its 160 ticks were over in 3 of 5 runs before the repeat, launched 2 s after it, ticked at all)
LOAD_DURATION = 4 * DURATION
GROUND_TRUTH = ("/world/robots", "/world/targets")
#: the supporting swarms (the realtime pair, the load) keep their 3 robots in one process: a robot process's
#: start-up (~6 s of CPU) is most of a short run's cost, and what they show (load, realtime's seeded parts)
#: does not depend on the layout
LOAD_ISOLATION = "group:3"


def other_domain(env: dict, offset: int = 1) -> str:
    """The ROS domain ``offset`` (1 or 2) above the test's own: test/conftest.py's worker_domain
    keeps those two free for this module (valid ids 0..101 on Linux with Fast DDS's port map)."""
    mine = int(env.get("ROS_DOMAIN_ID", "0"))
    return str(mine + offset if mine + offset <= 101 else mine - offset)


def launch(
    run_dir: Path, env: dict, seed: int, mode: str = "lockstep", duration: float = DURATION, isolation: str = "robot"
) -> subprocess.Popen:
    argv = [
        executable("swarm_launch"),
        *("--robots", str(ROBOTS), "--duration", str(duration), "--seed", str(seed)),
        *("--mode", mode, "--record", str(run_dir), "--quiet", "--isolation", isolation),
        # a group process brings up its robots' nodes one after the other: minutes on a loaded machine
        *("--startup-timeout", "600"),
        # a slow tick on a loaded 2-core machine must stay slow, not late (a late robot keeps
        # its last command, which would make the run depend on timing)
        *("--set", "lockstep_timeout=60"),
    ]
    return subprocess.Popen(
        argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def finish(proc: subprocess.Popen, run_dir: Path, timeout: float = 900.0) -> dict:
    """Wait for one launcher run; return its summary plus the bag's ground-truth digests."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        os.killpg(proc.pid, signal.SIGINT)  # the launcher stops its children and finalises the bag
        out, err = proc.communicate(timeout=60)
        raise AssertionError(f"swarm_launch did not finish in {timeout} s\n{out[-2000:]}\n{err[-2000:]}") from exc
    assert proc.returncode == 0, f"swarm_launch exit {proc.returncode}\n{out[-3000:]}\n{err[-3000:]}"
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["finished_at"] = (run_dir / "summary.json").stat().st_mtime
    summary["bag"] = bag_digests(run_dir)
    return summary


def bag_digests(run_dir: Path) -> dict:
    """Per ground-truth topic: message count, stamps, sha256 of the CDR payloads in written order."""
    meta = yaml.safe_load((run_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    hashes = {topic: hashlib.sha256() for topic in GROUND_TRUTH}
    stamps: dict[str, list[int]] = {topic: [] for topic in GROUND_TRUTH}
    firsts: dict[str, bytes] = {}
    for name in meta["relative_file_paths"]:
        with open(run_dir / name, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=list(GROUND_TRUTH), log_time_order=False):
                hashes[channel.topic].update(len(message.data).to_bytes(4, "little") + message.data)
                firsts.setdefault(channel.topic, message.data)
                # std_msgs/Header first: 4 bytes CDR encapsulation, int32 sec, uint32 nanosec
                sec = int.from_bytes(message.data[4:8], "little", signed=True)
                nsec = int.from_bytes(message.data[8:12], "little")
                stamps[channel.topic].append(sec * 10**9 + nsec)
    return {
        topic: {
            "count": len(stamps[topic]),
            "stamps": stamps[topic],
            "sha256": hashes[topic].hexdigest(),
            "first": firsts.get(topic, b""),
        }
        for topic in GROUND_TRUTH
    }


def check_complete(summary: dict, name: str, ticks: int = TICKS) -> None:
    """Every tick ran, nobody was late (a late tick makes a run timing-dependent), and the bag
    holds the ground truth of every tick plus the final state, once each, in stamp order."""
    assert summary["mode"] == "lockstep" and summary["ticks"] == ticks, (name, summary["ticks"])
    late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
    assert not late, f"{name}: late robot-ticks {late}"
    assert all(r["commands"] == ticks and r["distance_travelled"] > 0.01 for r in summary["robots"]), name
    dt_ns = 50_000_000
    for topic, bag in summary["bag"].items():
        assert bag["stamps"] == [k * dt_ns for k in range(ticks + 1)], f"{name}: {topic} stamps in the bag"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, ros_env) -> dict[str, dict]:
    """The module's five runs (see the module docstring), by name: reference, realtime_a,
    realtime_b (phase 1), repeat, load (phase 2)."""
    tmp_path = tmp_path_factory.mktemp("determinism")
    # phase 1: the reference in this domain, the realtime pair in the two above, all at once
    phase1 = {
        "reference": (ros_env, SEED, "lockstep"),
        "realtime_a": (dict(ros_env, ROS_DOMAIN_ID=other_domain(ros_env, 1)), SEED, "realtime"),
        "realtime_b": (dict(ros_env, ROS_DOMAIN_ID=other_domain(ros_env, 2)), SEED, "realtime"),
    }
    done = run_at_once(tmp_path, phase1)

    # phase 2: the repeat in this domain while a second swarm (another seed, recorded too) runs
    # in the next domain: its processes load the cores and its DDS traffic shares the host
    load_env = dict(ros_env, ROS_DOMAIN_ID=other_domain(ros_env))
    load_launched_at = time.time()
    load = launch(tmp_path / "load", load_env, OTHER_SEED, duration=LOAD_DURATION, isolation=LOAD_ISOLATION)
    try:
        time.sleep(2.0)  # the load swarm's start-up (process spawn, discovery) runs beside ours too
        done["repeat"] = finish(launch(tmp_path / "repeat", ros_env, SEED), tmp_path / "repeat")
    finally:
        done["load"] = finish(load, tmp_path / "load")
    done["load"]["launched_at"] = load_launched_at
    return done


def run_at_once(tmp_path: Path, plan: dict[str, tuple[dict, int, str]]) -> dict[str, dict]:
    """Launch every run of ``plan`` (name -> env, seed, mode) at once; their summaries by name."""
    # the realtime pair and the load swarm with their robots in one process (LOAD_ISOLATION), the
    # reference and the repeat in the default robot isolation
    launched_at = time.time()
    procs = {
        name: launch(tmp_path / name, env, seed, mode=mode, isolation="robot" if mode == "lockstep" else LOAD_ISOLATION)
        for name, (env, seed, mode) in plan.items()
    }
    try:
        done = {name: finish(proc, tmp_path / name) for name, proc in procs.items()}
        for summary in done.values():
            summary["launched_at"] = launched_at
        return done
    finally:
        for proc in procs.values():  # a failed first run must not leave the others running
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.communicate(timeout=60)


def test_same_seed_same_ground_truth_beside_another_swarm_and_another_seed_differs(runs):
    reference, repeat, loaded = runs["reference"], runs["repeat"], runs["load"]
    check_complete(reference, "reference")
    check_complete(repeat, "repeat")
    check_complete(loaded, "load", ticks=int(round(LOAD_DURATION * 20)))

    # the load really ran beside the repeat's ticking: summary.json is written at the last tick. "Ran" is from
    # its launch (its processes' start-up loads the cores too) to its last tick: on a fast host (RTF ~3,
    # 2026-12-23) the repeat's 80 ticks took 1.0 s, before the load swarm's group process began to tick
    def ticking(s: dict) -> tuple[float, float]:
        return s["finished_at"] - s["wall_time"], s["finished_at"]

    (r0, r1), (l0, l1) = ticking(repeat), (loaded["launched_at"], loaded["finished_at"])
    overlap = max(0.0, min(r1, l1) - max(r0, l0))
    assert overlap >= 0.5 * (r1 - r0), f"the load swarm ran beside only {overlap:.1f} s of the repeat's {r1 - r0:.1f} s"
    # and each of the realtime pair was up (starting its processes, or ticking) while the reference ticked:
    # both load it. Their ticking alone need not overlap it: on a fast host (RTF ~3, 2026-12-23) the
    # reference's 80 ticks took ~1.5 s and were over 0.35 s before realtime_b's group process began to tick
    for name in ("realtime_a", "realtime_b"):
        (f0, f1), (o0, o1) = ticking(reference), (runs[name]["launched_at"], runs[name]["finished_at"])
        assert min(f1, o1) - max(f0, o0) > 0.0, f"{name} was not running beside the reference's ticking"

    # same scenario and seed: bit-identical ground truth, by both witnesses
    assert repeat["ground_truth_sha256"] == reference["ground_truth_sha256"], "world_sim's ground-truth digest"
    for topic in GROUND_TRUTH:
        assert repeat["bag"][topic]["sha256"] == reference["bag"][topic]["sha256"], f"recorded {topic} differs"
    assert [r["final_pose"] for r in repeat["robots"]] == [r["final_pose"] for r in reference["robots"]]

    # another seed: another run (other placement from the very first message on)
    assert loaded["ground_truth_sha256"] != reference["ground_truth_sha256"]
    assert loaded["bag"]["/world/robots"]["sha256"] != reference["bag"]["/world/robots"]["sha256"]
    assert loaded["bag"]["/world/robots"]["first"] != reference["bag"]["/world/robots"]["first"]


def test_realtime_keeps_the_seeded_parts_the_same(runs):
    """Realtime (README, docs/architecture.md §4): what does not depend on scheduling stays fixed.
    Two realtime runs of the same seed at once, one per domain, each loading the other (and the
    lockstep reference beside them): the same stamps, the same initial placement (the first
    /world/robots message) and the same /world/targets stream, though which command meets which
    tick is up to the scheduler."""
    pair = {name: runs[name] for name in ("realtime_a", "realtime_b")}
    for name, run in pair.items():
        assert run["mode"] == "realtime" and run["ticks"] == TICKS, (name, run["ticks"])
        for topic, bag in run["bag"].items():
            assert bag["stamps"] == [k * 50_000_000 for k in range(TICKS + 1)], f"{name}: {topic} stamps in the bag"
    a, b = pair["realtime_a"]["bag"], pair["realtime_b"]["bag"]
    assert a["/world/targets"]["sha256"] == b["/world/targets"]["sha256"]
    assert a["/world/robots"]["first"] == b["/world/robots"]["first"]
