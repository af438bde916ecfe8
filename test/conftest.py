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

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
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
    "test_bad_input": "proc",
    "test_bag": "unit",
    "test_cdr": "unit",
    "test_bag_rosbag2": "unit",
    "test_base_control": "unit",
    "test_base_driver_join": "ros",
    "test_camera_render": "unit",
    "test_conventions": "proc",
    "test_dds_profile": "unit",
    "test_determinism": "e2e",
    "test_ekf": "unit",
    "test_fault_recovery": "e2e",
    "test_faults": "unit",
    "test_faults_launch": "e2e",
    "test_floor_matches_graph": "proc",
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


def pytest_configure(config: pytest.Config) -> None:
    for tier in TIERS:
        config.addinivalue_line("markers", f"{tier}: test tier (see test/conftest.py)")


def tier_of(item: pytest.Item) -> str:
    own = [m.name for m in item.iter_markers() if m.name in TIERS]
    if own:
        return own[0]  # the closest mark: the test's own, then its module's
    module = item.module.__name__.rsplit(".", 1)[-1] if item.module else ""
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
    for item in items:
        tier = tier_of(item)
        if not any(m.name == tier for m in item.iter_markers()):
            item.add_marker(getattr(pytest.mark, tier))
        (selected if not wanted or tier in wanted else deselected).append(item)
    if deselected:
        config.hook.pytest_deselected(items=deselected)
    # whole modules, the longest first: pytest-xdist (--dist loadscope) hands each worker the next
    # module in this order, so the long runs start at once and the short modules fill in beside them
    selected.sort(key=lambda item: module_rank(item.module.__name__.rsplit(".", 1)[-1] if item.module else ""))
    items[:] = selected


#: The modules that take longest, longest first; the rest follow by tier (e2e, proc, ros, unit), each
#: in collection order. scripts/test passes --no-loadscope-reorder, or pytest-xdist would reorder the
#: modules by their number of tests. xdist hands each worker two modules at the start (the 1st and
#: 3rd, the 2nd and 4th), then the next module to whichever worker is free. The main job
#: (test_swarm_launch_e2e: 7 robots x 60 s through swarm_launch, recorded and reported) is the one whole
#: run left and the longest by far, so it starts first and the other worker works through the rest
#: beside it; the long floor runs (test_tracking_e2e, test_fault_recovery, the slow-target run of
#: test_swarm_e2e: one process, one core each) and the short swarms follow, the longest first, so that
#: the last module to finish is a short one. The CPU each takes: the table of the slow tier in
#: scripts/test.
LONGEST_MODULES = (
    "test_swarm_launch_e2e",
    "test_floor_matches_graph",
    "test_faults_launch",
    "test_lockstep_under_load",
    "test_tracking_e2e",
    "test_determinism",
    "test_fault_recovery",
    "test_swarm_e2e",
    "test_multihost",
)


def module_rank(module: str) -> tuple[int, int]:
    if module in LONGEST_MODULES:
        return (0, LONGEST_MODULES.index(module))
    tier = MODULE_TIERS.get(module, "unit")
    return (1, ("e2e", "proc", "ros", "unit").index(tier))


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
