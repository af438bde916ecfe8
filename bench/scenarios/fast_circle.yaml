# One target on a 1.8 m circle at 0.25 m/s (half the robots' top speed), 7 robots.
# A run of bench/floor_sweep.py's outside set (docs/algorithms.md C.5 "The guard"); not a test fixture.
name: fast_circle
robots: {count: 7}
targets:
  - {appearance: blue, radius: 0.15, trajectory: {type: circle, center: [4.0, 4.0], radius: 1.8, speed: 0.25, phase: 1.0, clockwise: true}}
