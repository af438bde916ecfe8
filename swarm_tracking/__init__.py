"""swarm_tracking: a swarm of omni robots tracking moving targets by hybrid visual servoing.

Importing the package (or swarm_tracking.core) changes nothing in the environment. Each
executable's main() calls :func:`localhost_discovery_default` before rclpy.init, so that DDS
discovery stays on this host unless the user chose otherwise (docs/architecture.md §8).
"""

import os

__version__ = "0.1.0"


def localhost_discovery_default() -> None:
    """ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless already set (Fast DDS otherwise multicasts
    discovery on every interface). For executables' main(), before rclpy.init."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
