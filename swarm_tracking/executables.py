"""The executables of DESIGN.md §1, one table for setup.py and the tests.

name -> "module:function". Entries still pointing at swarm_tracking.unimplemented exit with
status 2 and say so; later issues repoint them.
"""

EXECUTABLES = {
    "world_sim": "swarm_tracking.nodes.world_sim:main",
    "ir_scanner": "swarm_tracking.unimplemented:ir_scanner",
    "camera": "swarm_tracking.unimplemented:camera",
    "observation": "swarm_tracking.unimplemented:observation",
    "local_interaction": "swarm_tracking.unimplemented:local_interaction",
    "target_tracker": "swarm_tracking.unimplemented:target_tracker",
    "hybrid_servo": "swarm_tracking.unimplemented:hybrid_servo",
    "nekf_estimator": "swarm_tracking.unimplemented:nekf_estimator",
    "base_driver": "swarm_tracking.unimplemented:base_driver",
    "robot": "swarm_tracking.unimplemented:robot",
    "swarm_launch": "swarm_tracking.unimplemented:swarm_launch",
    "swarm_record": "swarm_tracking.unimplemented:swarm_record",
    "swarm_replay": "swarm_tracking.unimplemented:swarm_replay",
    "swarm_report": "swarm_tracking.unimplemented:swarm_report",
}
