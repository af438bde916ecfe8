# The default targets with 15 robots in a 10 m arena.
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: fifteen
arena: {width: 10.0, height: 10.0}
robots: {count: 15, placement_box: [1.0, 1.0, 5.0, 5.0]}
