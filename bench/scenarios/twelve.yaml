# The default targets with 12 robots (docs/algorithms.md C.5 "The guard": 2 robot-wall contacts without it).
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: twelve
robots: {count: 12, placement_box: [0.8, 0.8, 4.5, 4.5]}
