# 9 robots and four targets leaving a central box diagonally (one target lost on each of seeds 1, 2).
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: four_targets
robots: {count: 9, placement_box: [3.0, 3.0, 5.0, 5.0]}
targets:
  - {appearance: red, radius: 0.15, trajectory: {type: line, start: [6.0, 6.0], velocity: [0.04, 0.04]}}
  - {appearance: blue, radius: 0.15, trajectory: {type: line, start: [2.0, 6.0], velocity: [-0.04, 0.04]}}
  - {appearance: green, radius: 0.15, trajectory: {type: line, start: [2.0, 2.0], velocity: [-0.04, -0.04]}}
  - {appearance: yellow, radius: 0.15, trajectory: {type: line, start: [6.0, 2.0], velocity: [0.04, -0.04]}}
