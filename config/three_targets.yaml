# Nine robots and three targets moving apart (issue 10: the swarm splits into one group per target).
# The robots start in the middle of the arena, every target within some robot's sensing boundary
# (d_max = 2.5 m); the targets leave in three directions at 0.06-0.08 m/s, so a swarm that keeps
# one lattice loses two of them.
name: three_targets
duration: 60.0
robots:
  count: 9
  placement_box: [2.5, 2.5, 5.5, 5.5]
# swarm.split_margin is the default's 1.2 m (it was 0.3 m here before 2026-12-24: docs/algorithms.md C.5 "The defaults")
targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line
      start: [6.0, 6.0]
      velocity: [0.05, 0.04]
  - appearance: blue
    radius: 0.15
    trajectory:
      type: line
      start: [2.0, 5.8]
      velocity: [-0.04, 0.04]
  - appearance: green
    radius: 0.15
    trajectory:
      type: line
      start: [4.0, 1.8]
      velocity: [0.0, -0.05]
