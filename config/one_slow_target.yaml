# Seven robots and one slow target moving on a line across the arena (used by the end-to-end test).
name: one_slow_target
duration: 60.0
robots:
  count: 7
  placement_box: [0.8, 0.8, 3.5, 3.5]
targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line
      start: [4.5, 4.5]
      velocity: [0.03, 0.02]
