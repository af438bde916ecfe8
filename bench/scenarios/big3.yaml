# 20 robots and three targets in a 12 m arena.
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: big3
arena: {width: 12.0, height: 12.0}
robots: {count: 20, placement_box: [3.0, 3.0, 9.0, 9.0]}
targets:
  - {appearance: red, radius: 0.15, trajectory: {type: line, start: [9.5, 9.5], velocity: [0.04, 0.03]}}
  - {appearance: blue, radius: 0.15, trajectory: {type: circle, center: [3.0, 9.0], radius: 1.0, speed: 0.08, phase: 0.0, clockwise: false}}
  - {appearance: green, radius: 0.15, trajectory: {type: line, start: [6.0, 2.5], velocity: [0.05, -0.02]}}
