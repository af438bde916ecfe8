"""Test-wide settings and the test tiers.

DDS must never leave this host (hard rule): the discovery range is set here, before anything
imports rclpy, and each test run gets its own ROS_DOMAIN_ID.

Tiers (one per test, assigned here, selected with ``-m`` or ``--tier``):

- ``unit``: the pure core and tools, no rclpy, no child process;
- ``ros``: real rclpy nodes inside the test process (quick);
- ``proc``: real processes exchanging real messages (node executables, world_sim, recorder);
- ``e2e``: whole runs through ``swarm_launch`` or a full swarm.

``scripts/test --fast`` runs ``unit`` and ``ros``. A module's tier is :data:`MODULE_TIERS`; in a
module of several tiers a test that starts processes (it asks for one of :data:`PROCESS_FIXTURES`)
is ``proc``, and a test may carry its own tier mark, which wins.
"""

import os
import random
import resource
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# numpy picks its SIMD kernels when it is imported: on a CPU with AVX-512 its sin, cos, exp... differ from the
# AVX2 ones in the last bits, and so do the lockstep digests (docs/architecture.md, Determinism). The digests of
# record are of the kernels below AVX-512, so the suite runs with those on every x86 host, and its children
# inherit the setting; NPY_DISABLE_CPU_FEATURES="" in the environment keeps numpy's own choice.
os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR")
if "numpy" in sys.modules and os.environ["NPY_DISABLE_CPU_FEATURES"]:
    raise RuntimeError("test/conftest.py: numpy was imported before NPY_DISABLE_CPU_FEATURES could be set")
if "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))


def worker_domain(base: int, worker: str) -> int:
    """The ROS domain of pytest-xdist worker ``gw<i>``: ``base + 3 i``, wrapped into 1..99, so
    no two workers share a graph and each keeps the two domains above its own free (at most 101)
    for a test that runs further swarms beside its own (test_determinism.other_domain)."""
    index = int(worker.removeprefix("gw") or 0)
    return (base - 1 + 3 * index) % 99 + 1


_worker = os.environ.get("PYTEST_XDIST_WORKER")  # set by pytest-xdist in each worker before it imports us
if _worker:
    os.environ["ROS_DOMAIN_ID"] = str(worker_domain(int(os.environ["ROS_DOMAIN_ID"]), _worker))

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

settings.register_profile("swarm", deadline=None, max_examples=60)
settings.load_profile("swarm")

TIERS = ("unit", "ros", "proc", "e2e")

#: Default tier of each test module (file stem). A module missing here is an error, so a new
#: test file has to choose.
MODULE_TIERS = {
    "test_assignment": "unit",
    "test_bad_input": "proc",
    "test_bag": "unit",
    "test_cdr": "unit",
    "test_bag_rosbag2": "unit",
    "test_base_control": "unit",
    "test_base_driver_join": "ros",
    "test_camera_render": "unit",
    "test_chain_flush": "ros",
    "test_chain_speed": "unit",
    "test_conventions": "proc",
    "test_dds_profile": "unit",
    "test_determinism": "e2e",
    "test_ekf": "unit",
    "test_fault_recovery": "e2e",
    "test_faults": "unit",
    "test_faults_launch": "e2e",
    "test_floor_matches_graph": "proc",
    "test_floor_sweep": "unit",
    "test_fuzz_nodes": "ros",
    "test_interaction": "unit",
    "test_intra_process": "ros",
    "test_launch": "unit",
    "test_layers": "unit",
    "test_lockstep_barrier": "unit",
    "test_lockstep_digest": "proc",
    "test_lockstep_under_load": "e2e",
    "test_multihost": "e2e",
    "test_nekf": "unit",
    "test_observation": "unit",
    "test_occlusion": "unit",
    "test_observation_speed": "unit",
    "test_record_taker": "ros",
    "test_replay": "proc",
    "test_replay_rosbag2": "proc",
    "test_report": "unit",
    "test_report_faults": "unit",
    "test_report_estimation": "unit",
    "test_robot_nodes": "proc",
    "test_runtime": "ros",
    "test_scenario": "unit",
    "test_sensors": "unit",
    "test_shadow_ekf": "ros",
    "test_stop_grace": "proc",
    "test_servo": "unit",
    "test_swarm_e2e": "e2e",
    "test_swarm_launch_e2e": "e2e",
    "test_tracking": "unit",
    "test_tracking_e2e": "e2e",
    "test_vision": "unit",
    "test_world": "unit",
    "test_world_step": "unit",
    "test_world_render": "unit",
    "test_world_cdr": "unit",
    "test_world_sim_node": "proc",
}

#: Fixtures that start real processes: a test asking for one is at least ``proc``.
PROCESS_FIXTURES = frozenset(
    {"ros_env", "servo_node", "node_processes", "harness", "recorded", "original", "ros_context"}
)

#: Tests of a ``unit`` module that start a process without a process fixture (``subprocess.run``
#: of an executable or of a crashing writer).
PROCESS_TESTS = frozenset(
    {
        "test_report_end_to_end_through_the_command_line",
        "test_not_a_bag_exits_2_with_one_line",
        "test_metrics_do_not_import_the_controllers",
        "test_sigkilled_writer_leaves_complete_chunks_and_recover_finalises",
        "test_bench_chain_feed_forward_cuts_the_steady_lag_tenfold",
        "test_the_launcher_gives_its_children_the_profile",
    }
)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--tier", default="", help="comma-separated tiers to run (unit, ros, proc, e2e); default all")
    parser.addoption(
        "--cpu-durations",
        type=int,
        default=None,
        metavar="N",
        help="list the N test phases that took most CPU (the test process and every child it reaped), "
        "and the sums of CPU and wall time over all phases (0: the sums only)",
    )


def cpu_seconds() -> float:
    """User + system CPU of this process and of every child process it has reaped (a child's own
    reaped children included: swarm_launch waits for its robots, world_sim and recorder)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Each phase's CPU (cpu_seconds between its start and its report) goes into the report's
    user_properties as ``("cpu_s", seconds)``: pytest-xdist carries it to the controller, which sums it up
    (--cpu-durations). Wall time on a shared 2-core machine says how loaded it was; CPU what a test costs."""
    outcome = yield
    start = getattr(item, "_cpu_mark", None)
    now = cpu_seconds()
    item._cpu_mark = now  # the next phase starts where this one's report is made
    if start is not None:
        outcome.get_result().user_properties.append(("cpu_s", now - start))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    item._cpu_mark = cpu_seconds()  # before any fixture of the item is set up


_phases: list[tuple[float, float, str, str]] = []  # (cpu s, wall s, phase, nodeid), on the controller


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    cpu = dict(report.user_properties).get("cpu_s")
    if cpu is not None:
        _phases.append((float(cpu), float(report.duration), report.when, report.nodeid))


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    n = config.getoption("--cpu-durations")
    if n is None or not _phases:
        return
    tr = terminalreporter
    tr.write_sep("=", f"CPU of the {min(n, len(_phases))} costliest phases (the test process and its reaped children)")
    for cpu, wall, when, nodeid in sorted(_phases, reverse=True)[:n]:
        tr.write_line(f"{cpu:8.2f}s cpu {wall:8.2f}s wall  {when:8s} {nodeid}")
    total_cpu, total_wall = sum(p[0] for p in _phases), sum(p[1] for p in _phases)
    tr.write_line(f"sum over {len(_phases)} phases: {total_cpu:.1f} s of CPU, {total_wall:.1f} s of wall time")


def pytest_configure(config: pytest.Config) -> None:
    for tier in TIERS:
        config.addinivalue_line("markers", f"{tier}: test tier (see test/conftest.py)")


def tier_of(item: pytest.Item) -> str:
    own = [m.name for m in item.iter_markers() if m.name in TIERS]
    if own:
        return own[0]  # the closest mark: the test's own, then its module's
    module = module_name(item)
    if module not in MODULE_TIERS:
        raise pytest.UsageError(f"{item.nodeid}: module {module!r} has no tier in test/conftest.py MODULE_TIERS")
    tier = MODULE_TIERS[module]
    name = getattr(item, "originalname", item.name)
    if tier in ("unit", "ros") and (PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())) or name in PROCESS_TESTS):
        tier = "proc"
    return tier


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    wanted = {t for t in config.getoption("--tier").split(",") if t}
    unknown = wanted - set(TIERS)
    if unknown:
        raise pytest.UsageError(f"--tier: unknown tier(s) {sorted(unknown)}; choose from {', '.join(TIERS)}")
    selected, deselected = [], []
    tiers: dict[str, str] = {}  # nodeid -> tier, each item's worked out once
    for item in items:
        tier = tiers[item.nodeid] = tier_of(item)
        if not any(m.name == tier for m in item.iter_markers()):
            item.add_marker(getattr(pytest.mark, tier))
        (selected if not wanted or tier in wanted else deselected).append(item)
    if deselected:
        config.hook.pytest_deselected(items=deselected)
    # the longest work units first (see UNIT_SECONDS): pytest-xdist (--dist loadgroup) hands each worker the
    # next unit in this order, so the long runs start at once and the short tests fill in at the end
    groups = {item.nodeid: shared_fixture_group(item) for item in selected}
    units = {nodeid: group or nodeid for nodeid, group in groups.items()}  # what xdist schedules as one
    costs: dict[str, float] = {}
    first_seen: dict[str, int] = {}
    for i, item in enumerate(selected):
        group, unit = groups[item.nodeid], units[item.nodeid]
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
        costs[unit] = costs.get(unit, 0.0) + DEFAULT_SECONDS[tiers[item.nodeid]]
        first_seen.setdefault(unit, i)
    for item in selected:  # a measured figure replaces the defaults
        key = groups[item.nodeid] or f"{module_name(item)}::{getattr(item, 'originalname', item.name)}"
        if key in UNIT_SECONDS:
            costs[units[item.nodeid]] = UNIT_SECONDS[key]
    selected.sort(key=lambda item: (-costs[units[item.nodeid]], first_seen[units[item.nodeid]]))
    items[:] = selected


def module_name(item: pytest.Item) -> str:
    return item.module.__name__.rsplit(".", 1)[-1] if item.module else ""


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The module's name when the test uses a module- or session-scoped fixture of its own module (a run
    the module's tests share): pytest-xdist's loadgroup then keeps all of them on one worker, and the run
    happens once. Other tests are units of their own."""
    module_id = item.nodeid.split("::", 1)[0]
    info = getattr(item, "_fixtureinfo", None)
    for defs in info.name2fixturedefs.values() if info else ():
        for fixture in defs:
            if fixture.scope in ("module", "package", "session") and fixture.baseid == module_id:
                return module_name(item)
    return None


#: wall seconds (setup + call) of the slow tier's long work units, by module (its tests share one run) or by
#: module::test (each test's own run; all its parameters): the order of scripts/test's schedule, longest unit
#: first (longest-processing-time-first keeps the two workers finishing together). From two runs of
#: ``scripts/test --slow --durations=60`` on a shared 2-core machine (load average 14-22), the shorter wall of
#: the two: each ran beside the other worker's tests and other sessions, so the figures are inflated, by how
#: much depends on how much of a unit is CPU (a floor run) and how much waiting (test_replay: 15-18 s of CPU in
#: 122-148 s; its robots' start-up, its player's tick timeouts). A test missing here counts DEFAULT_SECONDS of
#: its tier. Only the order matters: update it from ``scripts/test --slow --durations=60`` when a unit moves by
#: more than its neighbours' gap (test_launch's fork/exec, layout, graph-audit and dead-robot runs were missing
#: and counted 4 s each: three of them started last, behind a minute of short tests).
UNIT_SECONDS = {
    "test_replay": 122.0,  # the recorded run and its replays
    "test_tracking_e2e": 88.0,  # 60 s of three_targets on the floor
    "test_swarm_launch_e2e": 75.0,  # the main job: 7 robots x 60 s through swarm_launch --record --report
    "test_launch::test_fork_and_exec_spawned_runs_give_the_same_ground_truth_and_reap_every_child": 56.0,
    "test_faults_launch": 55.0,  # two launcher runs with faults, the floor of one, its report, an unplanned death
    "test_launch::test_process_layouts_give_the_same_lockstep_trajectories": 54.0,
    "test_determinism": 48.0,
    "test_bag::test_sigint_mid_run_finalises_the_bag": 28.0,
    "test_floor_matches_graph::test_a_launcher_run_of_three_targets_is_the_floors_and_so_is_its_report": 27.0,
    "test_lockstep_under_load::test_nine_robots_beside_a_cpu_hog_miss_no_tick_and_keep_the_ground_truth": 26.0,
    "test_fault_recovery": 25.0,
    "test_launch::test_graph_audit_robots_only_talk_inside_their_namespace_and_ctrl_c_stops_all": 23.0,
    "test_multihost::test_world_and_robots_on_three_hosts_match_the_one_host_run": 22.0,
    "test_floor_matches_graph::test_the_floor_reproduces_the_graphs_lockstep_ground_truth": 20.0,
    "test_multihost::test_static_peers_join_the_hosts_where_multicast_does_not_pass": 18.0,
    "test_swarm_e2e::test_seven_robots_track_a_slow_target_closely_without_touching_it": 17.0,
    "test_bag": 15.0,  # the recorded run its tests share
    "test_launch::test_a_dead_robot_stops_the_run_and_says_which": 14.0,
    "test_replay_rosbag2::test_a_five_file_rosbag2_split_bag_replays_all_its_messages": 11.0,
    "test_robot_nodes": 11.0,  # its node processes, shared (by its tests' defaults: 30 s, an eighth place)
    "test_report": 9.0,  # the report's command line on the synthetic bag
    "test_lockstep_digest::test_short_lockstep_run_reproduces_the_recorded_ground_truth": 9.0,
    "test_swarm_e2e::test_three_robots_form_an_equilateral_triangle_without_collisions": 8.0,
}
DEFAULT_SECONDS = {"e2e": 15.0, "proc": 4.0, "ros": 1.0, "unit": 0.2}


@pytest.fixture(scope="session")
def ros_env() -> dict:
    """Environment for child processes that touch rclpy."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def context():
    """rclpy's default context, initialised for one test (shut down after it, unless the test did)."""
    import rclpy

    rclpy.init()
    yield
    if rclpy.ok():
        rclpy.shutdown()
