"""robot: the eight nodes of one robot (or of several robots) in one process (docs/architecture.md §5).

One process per robot is the default layout of the launcher: the eight nodes share one rclpy
context and one DDS participant. For large swarms several robots share a process (Fast DDS
degrades past ~100 participants on one host).

    robot --namespace /robot_3 [--ros-args ...]
    robot --namespace /robot_0 /robot_1 /robot_2 --ros-args --params-file config/robot.yaml
    robot --namespace /robot_0 /robot_1 --kill /robot_1@40     # robot_1's nodes end at sim time 40 s

``--kill NS@T`` (a ``kill`` fault in ``--isolation group:K``, where one process hosts several
robots and the launcher cannot kill one of them by signal): when the process's simulated time
(``/clock``) reaches T, that robot's eight nodes are destroyed and the others go on.
"""

from __future__ import annotations

import argparse
import re
import sys
import time

import rclpy
from rclpy.utilities import remove_ros_args

from swarm_tracking.ros.runtime import STOP_ERRORS, ProcessRuntime, is_stop

ROBOT_EPILOG = """parameters: those of the eight nodes (config/robot.yaml: /** for all of them, /**/<node>
for one, e.g. /**/target_tracker); `<node> --help` lists each node's with default, range and
whether it is read_only or dynamic.

ROS arguments (after --ros-args):
  -p NAME:=VALUE           a parameter of every node of the process
  --params-file FILE       parameters from a YAML file (config/robot.yaml's layout)
  -r FROM:=TO              remap a topic, e.g. -r tf:=/tf -r tf_static:=/tf_static
(the namespace comes from --namespace, not from -r __ns)"""


def node_classes() -> list:
    """The eight nodes of a robot, downstream first so that each subscription exists before its
    publisher starts sending."""
    from swarm_tracking.nodes.base_driver import BaseDriver
    from swarm_tracking.nodes.camera import Camera
    from swarm_tracking.nodes.hybrid_servo import HybridServoNode
    from swarm_tracking.nodes.ir_scanner import IrScanner
    from swarm_tracking.nodes.local_interaction import LocalInteraction
    from swarm_tracking.nodes.nekf_estimator import NekfEstimator
    from swarm_tracking.nodes.observation import Observation
    from swarm_tracking.nodes.target_tracker import TargetTracker

    return [BaseDriver, HybridServoNode, LocalInteraction, TargetTracker, NekfEstimator, Observation, Camera, IrScanner]


def normalise_namespace(ns: str) -> str:
    ns = "/" + ns.strip("/")
    if ns == "/":
        raise argparse.ArgumentTypeError("a robot needs a namespace such as /robot_0")
    return ns


def create_robot_nodes(namespaces: list[str], context=None) -> list:
    nodes = []
    for ns in namespaces:
        for cls in node_classes():
            kwargs = {"namespace": ns}
            if context is not None:
                kwargs["context"] = context
            if getattr(cls, "DEFERRED_ACTIVATION", False):
                kwargs["activate_now"] = False  # activated once the chain is connected
            nodes.append(cls(**kwargs))
    return nodes


def wait_until_connected(nodes: list, executor, timeout: float) -> bool:
    """Spin until every input and every chain output of the robots' nodes is matched and each
    base_driver knows the world's command reader, and only then let base_driver offer its
    command: world_sim counts a robot as live from its command publisher on, so the chain must be
    complete by then, and the command's writer must match the world's reader as it is created
    (BaseDriver.world_reader_known; docs/dependency-costs.md: discovery takes up to seconds).
    False when the time is up or the process is stopped meanwhile (Ctrl-C: rclpy.ok() is then false;
    the context can go down under a spin, whose rcl error is a stop, not a failure: runtime.is_stop)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and rclpy.ok():
        try:  # the graph queries below can meet the dead context too, not only the spin
            if all(not node.unmatched_topics() for node in nodes if hasattr(node, "unmatched_topics")) and all(
                node.world_reader_known() for node in nodes if hasattr(node, "world_reader_known")
            ):
                return True
            executor.spin_once(timeout_sec=0.05)
        except STOP_ERRORS as err:
            if not is_stop(err):
                raise
            return False
    return False


def parse_kill(text: str) -> tuple[str, float]:
    """``NS@T`` -> (namespace, simulated seconds)."""
    match = re.fullmatch(r"(.+)@([0-9.eE+]+)", text)
    if not match:
        raise argparse.ArgumentTypeError(f"expected NS@T such as /robot_1@40, got {text!r}")
    try:
        return normalise_namespace(match.group(1)), float(match.group(2))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{match.group(2)!r} is not a time in seconds") from None


def spin_with_kills(runtime: ProcessRuntime, nodes: list, kills: dict[str, float]) -> None:
    """Spin until shutdown; destroy each robot's nodes once the simulated time reaches its kill time."""
    import rclpy

    from swarm_tracking.ros.runtime import STOP_ERRORS, is_stop

    pending = dict(kills)
    try:
        while rclpy.ok() and pending:
            runtime.executor.spin_once(timeout_sec=0.1)
            alive = [n for n in nodes if n in runtime.nodes]
            if not alive:
                break
            now_s = alive[0].get_clock().now().nanoseconds * 1e-9
            for ns in [ns for ns, t in pending.items() if now_s >= t]:
                del pending[ns]
                doomed = [n for n in alive if n.get_namespace() == ns]
                if doomed:
                    doomed[0].get_logger().warning(f"kill fault: destroying the nodes of {ns} at t = {now_s:.2f} s")
                for node in doomed:
                    runtime.executor.remove_node(node)
                    runtime.nodes.remove(node)
                    node.destroy_node()
    except STOP_ERRORS as err:  # Ctrl-C, or a spin racing SIGINT's shutdown (runtime.is_stop)
        if not is_stop(err):
            raise
        return
    runtime.spin()


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(
        prog="robot",
        usage="robot [-h] --namespace NS [NS ...] [--connect-timeout S] [--kill NS@T] [--ros-args [-p NAME:=VALUE ...] "
        "[--params-file FILE]]",
        description=__doc__,
        epilog=ROBOT_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--namespace",
        "-n",
        nargs="+",
        type=normalise_namespace,
        required=True,
        help="namespace(s) of the robot(s) this process hosts, e.g. /robot_0",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=30.0,
        help="seconds to wait for the internal topics to connect before commanding (default 30)",
    )
    parser.add_argument(
        "--kill",
        action="append",
        default=[],
        type=parse_kill,
        metavar="NS@T",
        help="destroy robot NS's nodes when the simulated time reaches T s "
        "(a kill fault in one process of several robots)",
    )
    options = parser.parse_args(remove_ros_args(argv)[1:])
    kills = dict(options.kill)
    unknown = sorted(set(kills) - set(options.namespace))
    if unknown:
        parser.error(f"--kill {unknown[0]}: not one of this process's --namespace")
    with ProcessRuntime(argv) as runtime:  # the project's DDS defaults, rclpy init, one executor
        nodes = [runtime.add(node) for node in create_robot_nodes(options.namespace)]
        connected = wait_until_connected(nodes, runtime.executor, options.connect_timeout)
        if not rclpy.ok():
            return 0  # stopped while it waited
        if not connected:
            nodes[0].get_logger().warning("internal topics not all connected; starting anyway")
        for node in nodes:
            if hasattr(node, "activate"):
                node.activate()
        if kills:
            spin_with_kills(runtime, nodes, kills)
        else:
            runtime.spin()
    return 0


if __name__ == "__main__":
    sys.exit(main())
