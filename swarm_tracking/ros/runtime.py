"""The process runtime shared by every executable (docs/architecture.md §1, §8): the DDS
transport defaults, rclpy init, the executor, spinning until shutdown, and teardown.

A process that starts nodes does::

    with ProcessRuntime(args) as runtime:
        runtime.add(SomeNode())
        runtime.spin()

``run_node`` is that for a single-node executable. The launcher and the bag tools use
``make_executor`` and ``spin_until_shutdown`` for their own nodes.
"""

from __future__ import annotations

import os

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from swarm_tracking.ros.transport import apply_dds_defaults

apply_dds_defaults(os.environ)  # before any rclpy.init of this process


def spin_until_shutdown(executor, context=None) -> None:
    """Spin by spin_once so that Ctrl-C and shutdown are noticed promptly (docs/dependency-costs.md: plain
    spin() of some executors ignores signals)."""
    try:
        while rclpy.ok(context=context):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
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
    if os.environ.get("SWARM_EXECUTOR", "single") == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class ProcessRuntime:
    """rclpy init, one executor for every node of the process, and teardown on exit (nodes
    destroyed, context shut down). Ctrl-C and an external shutdown end ``spin`` quietly."""

    def __init__(self, args=None, **init_kwargs):
        apply_dds_defaults(os.environ)
        rclpy.init(args=args, **init_kwargs)
        self.nodes: list = []
        self.executor = make_executor()

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin(self) -> None:
        spin_until_shutdown(self.executor)

    def close(self) -> None:
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes.clear()
        if rclpy.ok():
            rclpy.shutdown()

    def __enter__(self) -> ProcessRuntime:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close()
        return exc_type is not None and issubclass(exc_type, (KeyboardInterrupt, ExternalShutdownException))


def run_node(node_class, args=None) -> int:
    """main() of a single-node executable (what `ros2 run swarm_tracking <node>` starts)."""
    with ProcessRuntime(args) as runtime:
        runtime.add(node_class())
        runtime.spin()
    return 0
