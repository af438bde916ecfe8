# swarm_tracking scenario: everything one run depends on (docs/architecture.md §6).
# Units SI, angles rad. Any scalar key can be overridden as a world_sim ROS parameter by its
# dotted path, e.g.  --ros-args -p robots.count:=3 -p seed:=7 -p duration:=20.0
name: default             # shown in logs and reports
seed: 1                   # every random choice of the run (placement, sensor noise) derives from it
duration: 60.0            # simulated seconds (the paper's runs are a minute; swarm_launch's default run)
mode: lockstep            # lockstep | realtime
real_time_factor: 1.0     # realtime mode only: simulated seconds per wall second
tick_rate: 20.0           # Hz: sensors, commands and the lockstep barrier run at this rate
physics_substeps: 10      # integration steps per tick
lockstep_timeout: 2.0     # wall seconds a tick waits for the robots' wheel commands
wait_for_robots: 0        # wait (up to startup_timeout) until this many robots are connected before the first tick; 0 = all robots.count
startup_timeout: 30.0     # wall seconds (0 = start at once, whoever is connected)

arena:
  width: 8.0              # x extent, m (world frame origin at the lower-left corner)
  height: 8.0             # y extent, m
  wall_height: 0.5        # for the camera

robot:
  radius: 0.185           # Robotino-sized disc, m
  height: 0.21            # m, for the camera
  mass: 11.0              # Table 1
  inertia: 0.0176         # Table 1, kg m^2
  wheel_radius: 0.04      # Table 1, true radius in the world
  wheel_distance: 0.135   # centre to wheel, m (docs/algorithms.md F)
  max_wheel_speed: 20.0   # rad/s -> 0.8 m/s top speed in every direction
  max_speed: 0.5          # m/s, the controllers' speed limit; targets must be slower
  max_torque: 0.5         # N m per wheel
  wheel_friction: 0.002   # viscous, N m s / rad
  wheel_slip: 0.0         # fraction of commanded torque lost to slip (0 = none)

robots:
  count: 7                # number of robots, named robot_0 .. robot_{N-1}
  placement: random       # random (seeded) in the placement box
  placement_box: [1.0, 1.0, 4.0, 4.0]   # xmin, ymin, xmax, ymax, m
  min_separation: 0.6     # between robot centres at start, m
  poses: []               # placement explicit: one [x, y, theta] per robot

targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line          # straight line, reflected at the walls
      start: [6.0, 5.0]
      velocity: [0.05, 0.08]
  - appearance: blue
    radius: 0.15
    trajectory:
      type: circle
      center: [5.0, 2.5]
      radius: 1.2
      speed: 0.1          # m/s along the circle
      phase: 0.0
      clockwise: false

ir:
  cells: 180              # one servo sweep, 2 deg a cell (docs/algorithms.md A.1)
  height: 0.05            # IR sensor height above the floor, m
  d_min: 0.05             # measured from the robot centre, m
  d_max: 2.5              # sensing boundary: returns beyond read 0, m
  range_noise_std: 0.005  # m
  dropout_prob: 0.01      # probability a cell returns 0

camera:
  width: 160              # px
  height: 120             # px
  hfov: 1.5708            # horizontal field of view, rad (90 deg)
  mount_x: 0.15           # ahead of the robot centre, m
  mount_z: 0.30           # above the floor (above target centres), m
  pixel_noise_std: 2.0    # grey levels
  max_range: 6.0          # m, nothing drawn beyond

swarm:
  d_u: 1.0                # desired lattice side, m (the paper's d_u); the launcher gives it to every robot
  target_feedforward: true  # eq. 2's v_p_hat in every tracking robot's translation (false: lattice goal alone)
  standoff: 0.05          # m, robot surface kept at least this far from the followed target's surface (< 0: off)
  virtual_distance: 0.0   # m, d_v of the virtual point r_v (0 = d_u, docs/algorithms.md C.2)
  attraction_gain: 1.0    # m, the added pull towards the target (core.tracking.target_attraction; 0 = the paper's r_v rule alone; docs/algorithms.md C.5)
  split_targets: true     # s1 / s2 only among neighbours bound for the same target (1/d^2); false = the paper's C.2-C.4
  split_margin: 1.2       # m, with split_targets also drop neighbours this much farther from the target than the robot (0 = off; 1.2 since 2026-12-24, docs/algorithms.md C.5 "The defaults")
  filter: nekf            # nekf | ekf: every robot's estimator (ekf: the comparison runs of bench/bench_tracking.py)

encoders:
  speed_noise_std: 0.02   # rad/s

mismatch:                 # per-robot unmodelled dynamics, seeded per robot and wheel (docs/algorithms.md F, E)
  enabled: true           # the one switch: false = every robot is exactly the nominal model above
  wheel_radius_error: 0.03  # std of each wheel's relative radius error (true r = wheel_radius (1 + e), |e| <= 3 std)
  wheel_slip: 0.05        # each wheel loses U(0, this) of its torque to slip, on top of robot.wheel_slip
  encoder_scale_error: 0.02 # std of each encoder's relative scale error (it reads (1 + k) times the true speed)

# robot node parameters this scenario sets, by node as in config/robot.yaml (which declares them, with ranges):
# e.g. {hybrid_servo: {position_gain: 2.0}, local_interaction: {front_goal: target}}; the launcher writes them into
# the run's robot_params.yaml (docs/architecture.md §6); those it derives from the keys above are set there
robot_parameters: {}

# faults injected during the run (docs/architecture.md "Faults"; swarm_launch --fault adds to this list):
# each {kind, robots, start, end, value}: kind kill | freeze | ir_dropout | camera_dropout | noise | target_speed | add
faults: []                # e.g. [{kind: kill, robots: [robot_2], start: 40.0}]
