# Seven robots below two targets that cross head on above them (docs/algorithms.md C.5 "The guard"): red and
# blue share their y at every instant and meet at x = 4 m after 28.6 s, so a robot that follows one of them
# near the meeting point has the other closing in from the side, outside its camera. With guard_distance 0
# (local_interaction) seed 1 has 2 robot-target contacts; with the default 0.3 m none.
name: crossing
duration: 60.0
robots:
  count: 7
  placement_box: [2.5, 1.0, 5.5, 3.5]
targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line
      start: [2.0, 5.0]
      velocity: [0.07, -0.03]
  - appearance: blue
    radius: 0.15
    trajectory:
      type: line
      start: [6.0, 5.0]
      velocity: [-0.07, -0.03]
