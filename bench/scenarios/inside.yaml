# One target starting among 7 robots.
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: inside
robots: {count: 7, placement_box: [2.0, 2.0, 5.0, 5.0]}
targets:
  - {appearance: green, radius: 0.15, trajectory: {type: line, start: [3.5, 3.5], velocity: [0.05, 0.06]}}
