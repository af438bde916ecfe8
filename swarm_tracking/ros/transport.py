"""DDS transport defaults of every process of the project (docs/architecture.md §8, issue 9).

No rclpy here: every executable's main() applies them before rclpy.init
(``swarm_tracking.localhost_discovery_default``, ``ros.runtime.ProcessRuntime``), and the launcher
applies them to its children's environment.

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: discovery stays on this host;
- on LOCALHOST, ``FASTRTPS_DEFAULT_PROFILES_FILE`` = :data:`FASTDDS_PROFILE`, the package's Fast
  DDS profile (a 16 MiB shared-memory segment, UDPv4 on 127.0.0.1 only, builtin transports off).
  A run across hosts (``SUBNET``, README "Robots on several hosts") gets no loopback profile.

A value the user set (in the environment, before the process starts) always wins; so does a
profile given as ``FASTDDS_DEFAULT_PROFILES_FILE`` (Fast DDS 3's name for the same variable).
The ROS 2 wheels' ``.pth`` hook re-executes every venv Python once with a copy of the
environment: what the user exported survives it, and these defaults are applied after it.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from pathlib import Path

#: The Fast DDS XML profile installed with the package (setup.py package_data).
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")

PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def apply_dds_defaults(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Set the project's DDS defaults in ``env`` (os.environ or a child's environment) where
    the user has not chosen; returns ``env``."""
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if env["ROS_AUTOMATIC_DISCOVERY_RANGE"] != "LOCALHOST":
        return env  # robots on several hosts: a loopback-only profile would cut them off
    if not any(env.get(name) for name in PROFILE_VARIABLES) and FASTDDS_PROFILE.is_file():
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)
    return env
