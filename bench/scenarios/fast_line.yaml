# One target at 0.29 m/s on a line reflected at the walls (C.5 "The guard": it drove a robot against a wall).
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: fast_line
robots: {count: 7}
targets:
  - {appearance: red, radius: 0.15, trajectory: {type: line, start: [5.0, 5.0], velocity: [0.25, 0.15]}}
