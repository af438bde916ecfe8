"""One thin rclpy node per file: parse messages, call swarm_tracking.core, publish."""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from swarm_tracking import localhost_discovery_default


def spin_until_shutdown(executor, context=None) -> None:
    """Spin by spin_once so that Ctrl-C and shutdown are noticed promptly (docs/dependency-costs.md: plain
    spin() of some executors ignores signals)."""
    try:
        while rclpy.ok(context=context):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # rclpy's RCLError (private module) is a RuntimeError
        # SIGINT's handler may shut the context down between the ok() check and the wait set
        # (seen once in CI at the end of a run): that is a normal stop, anything else is not
        if rclpy.ok(context=context):
            raise


def make_executor(context=None):
    """The executor of our processes: SingleThreadedExecutor, or rclpy's EventsExecutor with
    SWARM_EXECUTOR=events.

    The EventsExecutor is ~4x cheaper per message (docs/dependency-costs.md; world_sim + 3 robots, 600 lockstep
    ticks: 15.3 s wall against 24.4 s) but in this rclpy it now and then sits on a received
    message until the next one arrives on the same subscription (seen as a robot missing the
    lockstep barrier for the whole lockstep_timeout: 1 run in 4 of 2 robots x 80 ticks in one
    process; never in 4 runs single-threaded). A late tick breaks lockstep determinism, so
    correctness wins by default; the events executor stays an opt-in for large realtime runs."""
    import os

    if os.environ.get("SWARM_EXECUTOR", "single") == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(node_class, args=None) -> int:
    """main() of a single-node executable (what `ros2 run swarm_tracking <node>` starts);
    ``--help`` / ``-h`` print its usage and parameters without starting rclpy."""
    from swarm_tracking.ros.usage import help_requested, node_usage

    if help_requested(sys.argv if args is None else args):
        print(node_usage(node_class))
        return 0
    localhost_discovery_default()
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        executor = make_executor()
        executor.add_node(node)
        spin_until_shutdown(executor)
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
