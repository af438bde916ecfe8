"""swarm_tracking: a swarm of omni robots tracking moving targets by hybrid visual servoing.

Importing the package makes DDS discovery stay on this host unless the user chose otherwise
(docs/architecture.md §8): every executable imports it before rclpy, so the default holds everywhere.
"""

import os

__version__ = "0.1.0"

# Fast DDS otherwise multicasts discovery on every interface.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
