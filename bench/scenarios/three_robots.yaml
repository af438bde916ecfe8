# The default targets with 3 robots (seed 2: red's nearest robot 1.88 m at p95).
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: three_robots
robots: {count: 3, placement_box: [2.0, 2.0, 4.0, 4.0]}
