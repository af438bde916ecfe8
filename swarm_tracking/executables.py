"""The executables of DESIGN.md §1, one table for setup.py and the tests.

name -> "module:function". Entries still pointing at swarm_tracking.unimplemented exit with
status 2 and say so; later issues repoint them.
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
    "swarm_record": "swarm_tracking.unimplemented:swarm_record",
    "swarm_replay": "swarm_tracking.unimplemented:swarm_replay",
    "swarm_report": "swarm_tracking.unimplemented:swarm_report",
}
