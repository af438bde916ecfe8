"""swarm_tracking: a swarm of omni robots tracking moving targets by hybrid visual servoing.

Importing the package makes DDS discovery stay on this host unless the user chose otherwise
(docs/architecture.md §8): every executable imports it before rclpy, so the default holds everywhere.
"""

import os

from swarm_tracking.ros.transport import apply_dds_defaults

__version__ = "0.1.0"

# Fast DDS otherwise multicasts discovery on every interface, and its default shared-memory
# segment is too small for a swarm's images (swarm_tracking.ros.transport; the user's own values win).
apply_dds_defaults(os.environ)
