# issue 11 "Show it with: Freeze": one of 12 robots is frozen once the lattice has converged (its driver
# stops answering, its wheels lock: it stands still, counted live); the others must avoid it (no contact)
# and their lattice error must be back below 0.10 within 30 simulated seconds
# (bench/bench_faults.py; a 5-robot version runs in CI, test/test_fault_recovery.py).
# Choices, against the default scenario (which converges late, ~54 s for 7 robots):
# - the robots start in a 3.6 m x 3.6 m box (13 m^2 for 12 robots, about the density of a d_u = 1 m
#   triangular lattice, 1.15 robots/m^2) at least 0.8 m apart, so every robot senses its neighbours at
#   once and the lattice forms in ~10 s instead of gathering first;
# - one target, starting among them, moving slowly (0.05 m/s, a tenth of robot.max_speed), so the
#   lattice forms round it and then drifts with it: the others leave the frozen body behind;
# - the freeze at 20 s, after convergence; 55 s in all, so 35 s of recording follow it.
name: faults_freeze
duration: 55.0
robots:
  count: 12
  placement_box: [1.2, 1.2, 4.8, 4.8]
  min_separation: 0.8
targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line
      start: [3.0, 3.0]
      velocity: [0.04, 0.03]
faults:
  - kind: freeze
    robots: [robot_5]
    start: 20.0
