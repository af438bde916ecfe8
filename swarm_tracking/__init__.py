"""swarm_tracking: a swarm of omni robots tracking moving targets by hybrid visual servoing.

Importing the package (or swarm_tracking.core) changes nothing in the environment. Each
executable's main() calls :func:`localhost_discovery_default` before rclpy.init, so that DDS
discovery stays on this host unless the user chose otherwise (docs/architecture.md §8).
"""

import os

__version__ = "0.1.0"


def localhost_discovery_default() -> None:
    """The project's DDS defaults where the user has not chosen (swarm_tracking.ros.transport):
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (Fast DDS otherwise multicasts discovery on every
    interface) and, on LOCALHOST, the package's Fast DDS profile (a 16 MiB shared-memory segment,
    UDP on 127.0.0.1 only). For executables' main(), before rclpy.init."""
    from swarm_tracking.ros.transport import apply_dds_defaults

    apply_dds_defaults(os.environ)
