"""One thin rclpy node per file: parse messages, call swarm_tracking.core, publish.

The process runtime (DDS defaults, init, executor, spin, teardown) lives in
:mod:`swarm_tracking.ros.runtime`; its names are re-exported here for the node modules' ``main``.
"""

from __future__ import annotations

from swarm_tracking.ros.runtime import make_executor, run_node, spin_until_shutdown

__all__ = ["make_executor", "run_node", "spin_until_shutdown"]
