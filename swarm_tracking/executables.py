"""The executables of docs/architecture.md §1, one table for setup.py and the tests.

name -> "module:function" (setup.py's console scripts, the colcon install's lib/swarm_tracking/).
"""

EXECUTABLES = {
    "world_sim": "swarm_tracking.nodes.world_sim:main",
    "ir_scanner": "swarm_tracking.nodes.ir_scanner:main",
    "camera": "swarm_tracking.nodes.camera:main",
    "observation": "swarm_tracking.nodes.observation:main",
    "local_interaction": "swarm_tracking.nodes.local_interaction:main",
    "target_tracker": "swarm_tracking.nodes.target_tracker:main",
    "hybrid_servo": "swarm_tracking.nodes.hybrid_servo:main",
    "nekf_estimator": "swarm_tracking.nodes.nekf_estimator:main",
    "base_driver": "swarm_tracking.nodes.base_driver:main",
    "robot": "swarm_tracking.nodes.robot:main",
    "swarm_launch": "swarm_tracking.launcher.cli:main",
    "swarm_record": "swarm_tracking.bag.record_cli:main",
    "swarm_replay": "swarm_tracking.bag.player:main",
    "swarm_bag": "swarm_tracking.bag.cli:main",
    "swarm_report": "swarm_tracking.report.cli:main",
}
