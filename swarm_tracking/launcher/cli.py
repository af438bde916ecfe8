"""swarm_launch: one command that starts a swarm run, records it and reports on it.

Starts world_sim, the robots (one process per node, per robot, or K robots per process) and,
with --record, the recorder as child processes with their namespaces and parameters; waits
until every robot's nodes and the recorder are connected; opens world_sim's start gate; shows
the simulated time with the live real-time factor; and ends when world_sim has run the duration.
If a child dies it says which (with the end of its log), stops the rest, finalises the bag and
exits 1. Ctrl-C (or SIGTERM) stops every child within a few seconds, in order, the recorder
last, and leaves a finalised bag (exit 130).

    swarm_launch                                   # default scenario: 7 robots, 2 targets, 60 s
    swarm_launch --robots 3 --duration 20 --record runs/r3 --report
    swarm_launch --scenario config/one_slow_target.yaml --isolation node --seed 4
    swarm_launch --robots 40 --isolation group:8 --mode realtime --set real_time_factor=0.5

Faults (docs/architecture.md "Faults"): --fault KIND:ROBOTS@T[-T2][:VALUE], repeatable, e.g.

    swarm_launch --robots 12 --duration 90 --fault kill:robot_2,robot_7@40 --fault freeze:robot_3@20
    swarm_launch --fault ir_dropout:robot_4@20-35:0.5 --fault camera_dropout:robot_1@10-20
    swarm_launch --fault noise:robot_0@10-20:5 --fault target_speed:0@30:0.9 --fault add:robot_7@20

are appended to the scenario's ``faults:`` list. A planned kill is not a failure; any other
child death still is.

Each child's output goes to <run dir>/logs/<child>.log; the run dir is the bag directory with
--record, else --log-dir (default $ROS_LOG_DIR or ~/.ros/log, in swarm_launch_<time>/).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from swarm_tracking import localhost_discovery_default
from swarm_tracking.bag.recorder import ImagePolicy
from swarm_tracking.core.scenario import Scenario, ScenarioError, load_scenario, parse_fault
from swarm_tracking.interfaces import (
    CONNECTION_SUFFIX,
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    LAUNCH_FILE,
    LOG_DIR,
    RECORDER_NODE,
    RECORDER_READY,
    ROBOT_PARAMS_FILE,
    SCENARIO_FILE,
    START_GATE,
    SUMMARY_FILE,
    WORLD_SIM_NODE,
)
from swarm_tracking.launcher.children import Child, process_resources, start_child, stop_children
from swarm_tracking.launcher.connection import NodeLinks, unmatched_link
from swarm_tracking.launcher.plan import (
    ChildSpec,
    Isolation,
    executable_argv,
    plan_children,
    process_count,
    robot_parameters,
    scenario_for_file,
    write_yaml,
)
from swarm_tracking.launcher.progress import milestones_passed, progress_line
from swarm_tracking.launcher.spawn import SPAWN_METHODS, default_spawn, preload

#: the longest the launcher waits for a recorder that is still busy (CPU) finalising its bag
#: after SIGINT (children.stop_children's busy_max); a hung recorder gets SIGTERM after 20 s
RECORDER_STOP_MAX = 600.0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        """A bad option value: one line naming it (no usage block), exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm_launch", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", type=int, metavar="N", help="number of robots (scenario key robots.count)")
    p.add_argument(
        "--targets",
        type=int,
        metavar="M",
        help="number of targets: the scenario's first M, or more added at random (seeded)",
    )
    p.add_argument(
        "--scenario",
        default="default",
        metavar="FILE",
        help="scenario name in config/ or path to a scenario YAML (default: default)",
    )
    p.add_argument("--seed", type=int, metavar="S", help="seed of every random choice of the run (placement, noise)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="T",
        help="simulated seconds (default: the scenario's; 60 s in config/default.yaml)",
    )
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        help="lockstep: deterministic, as fast as the slowest robot; realtime: paced to wall time",
    )
    p.add_argument(
        "--isolation",
        default="robot",
        metavar="node|robot|group:K",
        help="process layout: one process per node, per robot (default), or K robots per process",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any scenario key by its dotted name, value in YAML (repeatable), e.g. --set ir.dropout_prob=0.05",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:ROBOTS@T[-T2][:VALUE]",
        help="inject a fault (repeatable): kill, freeze, ir_dropout, camera_dropout, noise, target_speed, add; "
        "e.g. --fault kill:robot_2,robot_7@40 --fault ir_dropout:robot_4@20-35:0.5 --fault target_speed:0@30:0.9",
    )
    p.add_argument(
        "--record", type=Path, metavar="DIR", help="record a rosbag2 (MCAP) bag into DIR, which must not hold a bag yet"
    )
    p.add_argument(
        "--images",
        metavar="MODE",
        help="camera images in the bag: all, none or every:K (default: the recorder's thinning)",
    )
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="record only these topics (default: all)")
    p.add_argument(
        "--report", action="store_true", help="after the run, compute the metrics and plots of the bag (needs --record)"
    )
    p.add_argument("--log-dir", type=Path, metavar="DIR", help="where the run's logs go without --record")
    p.add_argument(
        "--startup-timeout",
        type=float,
        default=90.0,
        metavar="S",
        help="wall seconds to wait for every process to connect (default 90)",
    )
    p.add_argument(
        "--spawn",
        choices=SPAWN_METHODS,
        default=default_spawn(),
        help="how the children start: fork them from the launcher, which imported their code once "
        "(no Python start-up and imports per child), or exec each as its own command "
        "(subprocess); a child started mid-run (add fault) is always exec'd "
        f"(default: $SWARM_SPAWN, else fork on Linux: {default_spawn()})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--dry-run", action="store_true", help="print the command line of every child and exit")
    return p


def scenario_overrides(options: argparse.Namespace) -> dict:
    overrides: dict = {}
    for item in options.set:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ScenarioError("--set", item, "expected KEY=VALUE, e.g. --set robots.count=5")
        try:
            overrides[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ScenarioError("--set", key.strip(), f"value {text!r} is not valid YAML ({err.problem})") from None
    for key, value in (
        ("robots.count", options.robots),
        ("targets.count", options.targets),
        ("seed", options.seed),
        ("duration", options.duration),
        ("mode", options.mode),
    ):
        if value is not None:
            overrides[key] = value
    return overrides


def with_cli_faults(scenario: Scenario, texts: list[str]) -> Scenario:
    """The scenario with the --fault faults appended to its own (one list, validated together);
    an error in a --fault names that option."""
    if not texts:
        return scenario
    parsed = [parse_fault(text) for text in texts]
    own = [f.to_dict() for f in scenario.faults]
    try:
        return scenario.with_overrides({"faults": own + parsed}, source="--fault")
    except ScenarioError as err:
        head, _, field = err.key.partition(".")
        index = int(head[len("faults[") : -1]) if head.startswith("faults[") and head.endswith("]") else -1
        if index >= len(own):
            raise ScenarioError(f"--fault {texts[index - len(own)]!r}", field or "fault", err.problem) from None
        raise


def child_env() -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # docs/architecture.md §8
    env["PYTHONUNBUFFERED"] = "1"
    return env


def default_log_dir() -> Path:
    base = Path(os.environ.get("ROS_LOG_DIR") or Path(os.environ.get("ROS_HOME", Path.home() / ".ros")) / "log")
    return base / time.strftime("swarm_launch_%Y%m%d-%H%M%S")


class Launch:
    """One run: the children, the launcher's own rclpy node (progress, start gate), the ending."""

    def __init__(self, options: argparse.Namespace, scenario: Scenario, isolation: Isolation, run_dir: Path):
        self.options, self.scenario, self.isolation, self.run_dir = options, scenario, isolation, run_dir
        self.children: list[Child] = []
        self.interrupted = 0
        self.sim_time = 0.0
        self.first_tick_wall: float | None = None
        self.failure: str | None = None
        self.tty = sys.stderr.isatty() and not options.quiet
        self.node = None
        self.later: list[ChildSpec] = []  # robots added by faults, started at their start_at
        self.planned_kills: set[str] = set()  # children ended by a kill fault (not failures)

    # ------------------------------------------------------------------ signals
    def on_signal(self, signum, _frame) -> None:
        self.interrupted += 1
        if self.interrupted >= 3:  # asked three times: no more waiting
            for child in self.children:
                child.signal_group(signal.SIGKILL)

    # ------------------------------------------------------------------ the run
    def specs(self) -> list[ChildSpec]:
        sc_file = write_yaml(
            self.run_dir / SCENARIO_FILE,
            scenario_for_file(self.scenario),
            "# the resolved scenario of this run (swarm_launch): load_scenario() reads it back",
        )
        params = write_yaml(
            self.run_dir / ROBOT_PARAMS_FILE,
            robot_parameters(self.scenario),
            "# robot parameters this run's scenario fixes (over config/robot.yaml)",
        )
        record_args = []
        if self.options.images:
            record_args += ["--images", self.options.images]
        if self.options.topics:
            record_args += ["--topics", *self.options.topics]
        return plan_children(
            self.scenario,
            self.isolation,
            sc_file,
            params,
            self.run_dir / SUMMARY_FILE,
            record_dir=self.options.record,
            record_args=record_args,
            startup_timeout=self.options.startup_timeout,
        )

    def start(self, specs: list[ChildSpec]) -> None:
        env = child_env()
        spawn = self.options.spawn
        now = [spec for spec in specs if spec.start_at is None]
        self.later = [spec for spec in specs if spec.start_at is not None]
        # the children's imports, once, before any thread (the launcher's rclpy.init comes later)
        failed = preload(now) if spawn == "fork" else {}
        for name, why in failed.items():
            print(f"swarm_launch: {name} is exec'd: its import failed in the launcher ({why})", file=sys.stderr)
        for spec in now:  # before rclpy.init: no DDS threads exist yet while we fork
            if self.interrupted:
                break  # Ctrl-C during the imports: the ending stops those already started
            how = "exec" if spec.executable in failed else spawn
            child = start_child(spec, self.run_dir / LOG_DIR, env, spawn=how)
            if child.spawn != how and child.spawn_note:
                print(f"swarm_launch: {child.name} is exec'd, not forked: {child.spawn_note}", file=sys.stderr)
            self.children.append(child)

    def apply_faults(self) -> None:
        """At /clock: start the robots added by faults, SIGKILL the process groups of killed ones."""
        for spec in [s for s in self.later if s.start_at is not None and self.sim_time >= s.start_at]:
            self.later.remove(spec)
            # exec'd beside the launcher's rclpy threads; with --spawn fork its launch.json entry says so
            child = start_child(
                spec, self.run_dir / LOG_DIR, child_env(), threads_running=True, spawn=self.options.spawn
            )
            self.children.append(child)
            print(f"swarm_launch: t = {self.sim_time:.2f} s: started {spec.name} (add fault)", file=sys.stderr)
        for child in self.children:
            at = child.spec.kill_at
            if at is not None and self.sim_time >= at and child.name not in self.planned_kills:
                if child.proc.poll() is not None:
                    continue  # died before its time: check_children reports it
                self.planned_kills.add(child.name)
                child.resources = process_resources(child.proc.pid)
                child.signal_group(signal.SIGKILL)
                print(f"swarm_launch: t = {self.sim_time:.2f} s: killed {child.name} (kill fault)", file=sys.stderr)

    def check_children(self, world_may_end: bool) -> bool:
        """False (and self.failure set) when a child ended that should not have."""
        for child in self.children:
            code = child.proc.poll()
            if code is None:
                continue
            if child.spec.role == "world" and world_may_end and code == 0:
                continue
            if child.name in self.planned_kills:
                continue
            self.failure = (
                f"{child.name} (pid {child.proc.pid}) exited with status {code} "
                f"after {time.monotonic() - child.started:.1f} s; the end of {child.log_path}:\n{child.log_tail()}"
            )
            return False
        return True

    def make_node(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Empty

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("swarm_launch")
        from swarm_tracking.ros.qos import LATCHED as latched

        self.gate_pub = node.create_publisher(Empty, START_GATE, latched)
        self.recorder_ready = False

        def on_ready(_msg):
            self.recorder_ready = True

        def on_clock(msg):
            self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9
            if self.first_tick_wall is None:
                self.first_tick_wall = time.monotonic()

        node.create_subscription(Empty, RECORDER_READY, on_ready, latched)
        self.node_connection: dict[str, bool] = {}
        self.node_links: dict[str, NodeLinks] = {}

        def on_robot_diagnostics(msg):
            for status in msg.status:
                if status.name.endswith(CONNECTION_SUFFIX):
                    name = status.name[: -len(CONNECTION_SUFFIX)]
                    self.node_links[name] = NodeLinks.from_values(status.values)
                    if name not in (WORLD_SIM_NODE, RECORDER_NODE):
                        self.node_connection[name] = status.message == "connected"

        # every robot node reports on /diagnostics (hardware_id = its robot); world_sim and the recorder too
        reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_robot_diagnostics, reliable)
        node.create_subscription(
            Clock, "/clock", on_clock, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        from swarm_tracking.ros.runtime import make_executor

        self.executor = make_executor()
        self.executor.add_node(node)
        self.node = node
        self.empty_msg = Empty
        return node

    def robots_connected(self) -> tuple[bool, str]:
        """Every node of every robot has said on ``/diagnostics`` that all its inputs and chain
        outputs are matched (ros.robot_node), world_sim and the recorder (when recording) have
        reported, and each writer's report shows every reader that another's report names
        (launcher.connection), which holds for any process layout; the launcher's own view of the
        graph would not do: DDS matches each pair of processes separately."""
        count = int(self.scenario.robots.count)
        connected = [name for name, ok in self.node_connection.items() if ok]
        if len(connected) < 8 * count:
            waiting = sorted(name for name, ok in self.node_connection.items() if not ok)
            return False, f"{len(connected)} of {8 * count} robot nodes connected" + (
                f" (waiting: {', '.join(waiting[:4])})" if waiting else ""
            )
        for reporter in (WORLD_SIM_NODE, *([RECORDER_NODE] if self.options.record is not None else [])):
            if reporter not in self.node_links:
                return False, f"waiting for {reporter}'s connection report"
        unmatched = unmatched_link(self.node_links)
        if unmatched is not None:
            return False, unmatched
        return True, "connected"

    def connect(self) -> bool:
        deadline = time.monotonic() + self.options.startup_timeout
        why = "starting"
        while time.monotonic() < deadline:
            if self.interrupted or not self.check_children(world_may_end=False):
                return False
            ok, why = self.robots_connected()
            if ok and (self.options.record is None or self.recorder_ready):
                settle = time.monotonic() + 0.2  # the last reports are up to a report period old
                while time.monotonic() < settle:
                    self.executor.spin_once(timeout_sec=0.05)
                self.gate_pub.publish(self.empty_msg())
                return True
            if ok:
                why = "waiting for the recorder"
            self.executor.spin_once(timeout_sec=0.1)
        self.failure = f"not connected after {self.options.startup_timeout} s: {why}"
        return False

    def watch(self) -> bool:
        """Until world_sim has run its duration: progress, and a dead child ends the run."""
        duration = float(self.scenario.duration)
        world = next(c for c in self.children if c.spec.role == "world")
        last_draw, last_sim = 0.0, 0.0
        while True:
            if self.interrupted:
                return False
            if self.later or any(c.spec.kill_at is not None for c in self.children):
                self.apply_faults()
            if not self.check_children(world_may_end=True):
                return False
            if not world.alive():
                return True
            # world_sim ends by itself (the others are stopped): sample it while it still runs
            world.resources = process_resources(world.proc.pid) or world.resources
            self.executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            wall = now - self.first_tick_wall if self.first_tick_wall else 0.0
            if self.tty and now - last_draw > 0.1:
                sys.stderr.write("\r" + progress_line(self.sim_time, duration, wall) + " ")
                sys.stderr.flush()
                last_draw = now
            elif not self.tty and not self.options.quiet and milestones_passed(last_sim, self.sim_time, duration):
                print(progress_line(self.sim_time, duration, wall), file=sys.stderr, flush=True)
            last_sim = self.sim_time

    def finish(self) -> None:
        """Stop in order: world and robots first, the recorder last so that it receives what
        they sent, then the recorder finalises its bag."""
        if self.tty:
            sys.stderr.write("\n")
        if self.node is not None and not self.interrupted:
            linger = time.monotonic() + 0.5
            while time.monotonic() < linger:
                self.executor.spin_once(timeout_sec=0.05)
        for child in self.children:
            if child.proc.poll() is None:
                child.resources = process_resources(child.proc.pid)
        stop_children([c for c in self.children if c.spec.role != "recorder"])
        # the recorder: 20 s, and more while it is still busy writing the bag (a large swarm's
        # drain and finalisation), up to RECORDER_STOP_MAX s
        stop_children([c for c in self.children if c.spec.role == "recorder"], grace=20.0, busy_max=RECORDER_STOP_MAX)
        if self.node is not None:
            import rclpy

            self.node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()

    def write_record(self, status: int, wall: float) -> None:
        record = {
            "argv": sys.argv,
            "status": status,
            "interrupted": bool(self.interrupted),
            "failure": self.failure,
            "isolation": str(self.isolation),
            "spawn": self.options.spawn,
            "wall_time": wall,
            "children": [
                {
                    "name": c.name,
                    "role": c.spec.role,
                    "pid": c.proc.pid,
                    "argv": c.spec.argv,
                    "exit_code": c.proc.poll(),
                    "spawn": c.spawn,
                    **({"spawn_note": c.spawn_note} if c.spawn_note else {}),
                    "planned_kill": c.name in self.planned_kills,
                    "log": str(c.log_path),
                    **c.resources,
                }
                for c in self.children
            ],
        }
        (self.run_dir / LAUNCH_FILE).write_text(json.dumps(record, indent=2))


def run_report(bag: Path) -> int:
    print(f"swarm_launch: report of {bag}", flush=True)
    return subprocess.call([*executable_argv("swarm_report"), str(bag)], env=child_env())


def main(argv: list[str] | None = None) -> int:
    options = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    localhost_discovery_default()  # the launcher's own node, and (child_env) every child
    try:
        isolation = Isolation.parse(options.isolation)
        if not options.startup_timeout > 0:
            raise ValueError(f"--startup-timeout must be > 0 seconds, got {options.startup_timeout}")
        if options.images is not None:
            ImagePolicy.parse(options.images)  # the recorder's check, before anything starts
        if options.report and options.record is None:
            raise ValueError("--report needs --record DIR (the report is computed from the bag)")
        if options.record is not None and any(options.record.glob("*.mcap")):
            raise ValueError(f"--record {options.record}: already holds a bag; choose a new directory")
        scenario = with_cli_faults(load_scenario(options.scenario, scenario_overrides(options)), options.fault)
    except (ScenarioError, ValueError) as err:
        print(f"swarm_launch: {err}", file=sys.stderr)
        return EXIT_USAGE
    run_dir = (options.record or options.log_dir or default_log_dir()).resolve()
    if options.record is not None:
        options.record = run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    launch = Launch(options, scenario, isolation, run_dir)
    specs = launch.specs()
    robots = int(scenario.robots.count)
    if options.dry_run:
        for spec in specs:
            print(" ".join(spec.argv))
        return EXIT_OK
    print(
        f"swarm_launch: scenario {scenario.name!r}, {robots} robots, {len(scenario.targets)} targets, "
        f"{scenario.duration} s {scenario.mode}, seed {scenario.seed}; isolation {isolation} "
        f"({process_count(robots, isolation)} robot processes); run dir {run_dir}",
        flush=True,
    )
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, launch.on_signal)
    started = time.monotonic()
    status = EXIT_OK
    try:
        launch.start(specs)
        launch.write_record(status, 0.0)  # which pid is which, while the run goes on
        launch.make_node()
        if not launch.connect() or not launch.watch():
            status = EXIT_INTERRUPTED if launch.interrupted else EXIT_FAILURE
    finally:
        launch.finish()
        launch.write_record(status, time.monotonic() - started)
    if options.record is not None:  # a recorder that was killed leaves an unfinished bag: make it whole
        from swarm_tracking.bag.recover import recover_if_unfinished

        if note := recover_if_unfinished(options.record):
            print(f"swarm_launch: {note}", file=sys.stderr, flush=True)
    if launch.interrupted:
        print(
            "swarm_launch: interrupted; every child stopped"
            + (f", bag finalised in {options.record}" if options.record else ""),
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if status != EXIT_OK:
        print(
            f"swarm_launch: {launch.failure}\nswarm_launch: stopped the other children"
            + (f"; the bag in {options.record} is finalised" if options.record else ""),
            file=sys.stderr,
        )
        return status
    summary_path = run_dir / SUMMARY_FILE
    if summary_path.exists():
        from swarm_tracking.core.run_summary import format_summary

        print(format_summary(json.loads(summary_path.read_text())), flush=True)
    recorder = next((c for c in launch.children if c.spec.role == "recorder"), None)
    if recorder is not None and recorder.proc.returncode != 0:
        print(
            f"swarm_launch: the recorder exited with status {recorder.proc.returncode}; see {recorder.log_path}",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    if options.report:
        return EXIT_FAILURE if run_report(options.record) != 0 else EXIT_OK
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
