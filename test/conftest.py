"""Test-wide settings. DDS must never leave this host (hard rule): the discovery range is set
here, before anything imports rclpy, and each test run gets its own ROS_DOMAIN_ID."""

import os
import random

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 101))

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

settings.register_profile("swarm", deadline=None, max_examples=60)
settings.load_profile("swarm")


@pytest.fixture(scope="session")
def ros_env() -> dict:
    """Environment for child processes that touch rclpy."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env
