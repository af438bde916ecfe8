# Two static targets in opposite corners, 7 robots between them (docs/algorithms.md D "Initial survey": seed 1's blue).
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: static_two
robots: {count: 7, placement_box: [3.0, 3.0, 5.0, 5.0]}
targets:
  - {appearance: red, radius: 0.15, trajectory: {type: line, start: [1.5, 6.5], velocity: [0.0, 0.0]}}
  - {appearance: blue, radius: 0.15, trajectory: {type: line, start: [6.5, 1.5], velocity: [0.0, 0.0]}}
