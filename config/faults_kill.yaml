# issue 11 "Show it with: Kill": 3 of 12 robots are killed once the lattice has converged; the
# survivors' lattice error must be back below 0.10 within 30 simulated seconds, with no collision
# (bench/bench_faults.py; a 5-robot version runs in CI, test/test_fault_recovery.py).
# Choices, against the default scenario (which converges late, ~54 s for 7 robots):
# - the robots start in a 3.6 m x 3.6 m box (13 m^2 for 12 robots, about the density of a d_u = 1 m
#   triangular lattice, 1.15 robots/m^2) at least 0.8 m apart, so every robot senses its neighbours at
#   once and the lattice forms in ~10 s instead of gathering first;
# - one target, starting among them, moving slowly (0.05 m/s, a tenth of robot.max_speed), so the
#   lattice forms round it and then drifts with it: the survivors leave the dead bodies behind;
# - the kill at 20 s, after convergence; 55 s in all, so 35 s of recording follow the kill.
name: faults_kill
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
  - kind: kill
    robots: [robot_2, robot_7, robot_9]
    start: 20.0
