import runpy
from glob import glob

from setuptools import find_packages, setup

package_name = "swarm_tracking"
# The executables table lives in the package so that the tests check the same list.
EXECUTABLES = runpy.run_path("swarm_tracking/executables.py")["EXECUTABLES"]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["ros/fastdds_profile.xml"]},  # the Fast DDS transport profile (issue 9)
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    # what the package imports at run time (package.xml's exec_depends name the same for rosdep);
    # rclpy and the message packages come from the ROS install (or the ros-jazzy-* wheels of
    # requirements.txt), tf2_msgs only from a ROS install (ros.tf)
    install_requires=[
        "setuptools",
        "numpy",
        "pyyaml",
        "opencv-python-headless",
        "filterpy",
        "torch",
        "mcap",
        "zstandard",
        "rosbags",
        "matplotlib",
    ],
    extras_require={"test": ["pytest", "pytest-timeout", "pytest-xdist", "hypothesis", "scipy"]},
    zip_safe=True,
    maintainer="swarm_tracking developers",
    maintainer_email="swarm-tracking@example.org",
    description="A swarm of omnidirectional robots tracking multiple moving targets by hybrid visual servoing",
    license="Apache-2.0",
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
