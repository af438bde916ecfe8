# Parameters of one robot's eight nodes (ROS 2 --params-file format). `/**` is every node in any
# namespace, `/**/target_tracker` the target_tracker of any robot (a plain `target_tracker:` key
# would match only a node named /target_tracker, never /robot_0/target_tracker).
# The comment after a value is the parameter's description; a leading [lo, hi] is its range.
# Defaults match config/default.yaml's robot model; the launcher passes a scenario's values.
/**:
  ros__parameters:
    mode: lockstep                 # lockstep | realtime: join inputs by exact stamp, or use the latest of each
    future_tolerance: 1.0          # [0.0, 3600.0] s: inputs stamped further ahead of the clock are dropped
    robot_radius: 0.185            # [0.01, 5.0] m, own body radius (also the neighbours': the swarm is uniform)
    target_radius: 0.15            # [0.01, 5.0] m, radius of the target balls (the appearance model)
    d_u: 1.0                       # [0.1, 10.0] m, desired lattice side (the paper's d_u)
    max_speed: 0.5                 # [0.01, 5.0] m/s, translation speed limit
    camera_mount_x: 0.15           # [0.0, 1.0] m, camera ahead of the robot centre
    camera_mount_z: 0.30           # [0.01, 2.0] m, camera above the floor
    target_choice: assignment      # assignment | preference: follow the target a nearest-pair assignment over this robot and its neighbours gives it, or the paper's largest 1/d^2 alone (core.tracking.TargetAssignment; target_tracker and nekf_estimator must agree; docs/algorithms.md C.6)
    target_memory: 5.0             # [0.0, 60.0] s, targets seen this recently stay in the assignment, carried by the odometry (core.tracking.TargetMemory)
    assignment_hysteresis: 0.3     # [0.0, 5.0] m, the assigned target counts this much nearer to its robot, so two about equally near do not swap it

/**/ir_scanner:
  ros__parameters:
    calibration_offset: 0.0        # [-1.0, 1.0] m, update step: corrected = scale * raw + offset (docs/algorithms.md A.2)
    calibration_scale: 1.0         # [0.5, 2.0] update step scale
    dropout_fill_tolerance: 0.15   # [0.0, 1.0] m, a single missing cell between returns this close is filled
    ir_mount_z: 0.05               # [0.0, 2.0] m, IR sensor height above the floor: the static TF base_link -> ir_link

/**/camera:
  ros__parameters:
    min_area_px: 6                 # [1, 100000] px, smaller colour blobs are ignored

/**/observation:
  ros__parameters:
    target_ir_radius: 0.11         # [0.0, 5.0] m, a target ball's section in the IR plane (0.15 m ball at 0.05 m)
    edge_threshold: 0.02           # [0.0, 1.0] m/cell, Sobel |G| above this (+ relative part) cuts a segment (A.3)
    edge_threshold_rel: 0.15       # [0.0, 5.0] relative part of the edge threshold (per metre of range)
    fit_tolerance: 0.0125          # [0.001, 0.5] m, RMS residual under which a line or circle fits (A.4)
    chord_tolerance: 0.05          # [0.0, 1.0] m, a robot's chord is at most 2 rho + this (A.4)
    min_segment_cells: 3           # [2, 360] segments with fewer cells are not recognised
    target_range_tolerance: 0.3    # [0.0, 1.0] IR range accepted for a target within this fraction of the size range
    target_cell_tolerance: 0.04    # [0.0, 1.0] m, IR returns this close to a target's disc belong to it
    occlusion_margin: 0.0          # [-0.5, 1.0] m, a target is flagged partly occluded when a nearer neighbour's disc widened by this covers part of its angular extent (core.observation.partly_occluded; what the flag changes: nekf_estimator occluded_measurement)

/**/target_tracker:
  ros__parameters:
    sensing_range: 2.5             # [0.1, 100.0] m, the sensing boundary SB (docs/algorithms.md C)
    virtual_distance: 0.0          # [0.0, 10.0] m, distance of the virtual point r_v (0 = d_u, docs/algorithms.md C.2)
    virtual_cap: -1.0              # [-1.0, 10.0] m, r_v no farther than the target's distance less this (0: at most at the target; < 0 off: the paper's d_v whatever the distance; measured worse, docs/algorithms.md C.5)
    target_half_angle: 1.0472      # [0.05, 1.5708] rad, half-angle of A(f_max) (pi/2 = the paper's half disc; 60 deg the default since 2026-12-24, docs/algorithms.md C.5 "The defaults")
    tie_tolerance: 0.05            # [0.0, 1.0] m, s1 / s2 candidates this close to the best are tied: the one nearest in bearing to f_max (or h) wins
    moving_speed: 0.05             # [0.0, 5.0] m/s, above this the heading h is the direction of motion, else +x
    ahead_rule: half_plane         # half_plane | nearer_target: A(f_max) is the paper's half disc, or only its neighbours nearer the target (core.tracking.choose_neighbours; nearer_target measured worse, docs/algorithms.md C.2)
    mutual_s1: keep                # keep | nearer_virtual | both_virtual: when this robot and its s1 would take each other as s1, nothing (the paper), the one nearer the target takes r_v, or both (core.tracking.mutual_s1; docs/algorithms.md C.2: nearer_virtual measured better on seed 1, worse on seed 3)
    split_targets: true            # s1 / s2 only among neighbours the 1/d^2 rule sends to the same target (core.tracking.same_target_neighbours); false = the paper's C.2-C.4
    split_margin: 1.2              # [0.0, 100.0] m, with split_targets also drop neighbours farther from the followed target than this robot by more than this, with or without their target in view (0 = off: the split by visible targets alone; 1.2 since 2026-12-24, docs/algorithms.md C.5 "The defaults"; C "Split by target")
    assigned_lead_beyond: 1.2      # [-1.0, 100.0] m, with target_choice assignment, a robot given a target farther than this takes r_v as s1 whoever is ahead: it leads towards it instead of being held by neighbours that follow another (< 0 = never, the paper's s1; core.tracking.choose_neighbours followed_leads_beyond; docs/algorithms.md C.6)

/**/local_interaction:
  ros__parameters:
    safety_distance: 0.5           # [0.0, 5.0] m, IR returns closer than this (from the centre) repel (docs/algorithms.md B)
    guard_distance: 0.3            # [0.0, 5.0] m, with an IR return closer than this (from the centre) the goal loses its components towards such returns and the push keeps its full strength (core.interaction.guard_goal, collision_avoidance's full_within; 0 = off; docs/algorithms.md C.5 "The guard")
    guard_nearest_within: 0.0      # [0.0, 3.1416] rad, only the returns nearest the robot within this angle either side constrain the guard's goal, one per ball or wall, so a move along the tangent past a body is kept (0 = every return within guard_distance; core.interaction.guard_goal; docs/algorithms.md C.6)
    step_aside_horizon: 1.0        # [0.0, 100.0] s, a robot its followed target will reach within this time, closer than the standoff, steps out of the target's path when an IR return within safety_distance blocks its retreat (core.tracking.step_aside, retreat_blocked; 0 = off; docs/algorithms.md C.6)
    attraction_gain: 1.0           # [0.0, 10.0] m, the followed target's pull on the goal (core.tracking.target_attraction; 0 = the paper's r_v rule alone)
    attraction_robots: front       # front | all: pulled are only the robots with nobody ahead (s1 = r_v), or every robot that sees its target
    front_goal: triangle           # triangle | target: a front robot (s1 = r_v) forms the paper's triangle with r_v and s2, or leaves s2 out and heads for d_u short of its target like a lone robot (core.tracking.tracking_goal; docs/algorithms.md C.5)
    attraction_stop: 0.8           # [0.0, 10.0] m, the pull fades out within this distance of the target (0 = d_u); with gain 0.75 a front robot rests ~0.9-1.0 m off (docs/algorithms.md C.5)
    avoidance_gain: 1.0            # [0.0, 10.0] how far (m per m of penetration) the goal moves away from them
    standoff: 0.05                 # [-1.0, 5.0] m, the goal keeps the robot surface this far from the followed target's surface (< 0: off)
    standoff_path: tangent         # radial | tangent: a goal inside the standoff disc goes to its rim along the line from the target, or a move that would cross the disc turns onto the tangent to it on the goal's side (core.tracking.keep_standoff; docs/algorithms.md C.5)

/**/hybrid_servo:
  ros__parameters:
    strategy: hybrid               # hybrid | ibvs | pbvs: the product (PBVS translation + IBVS rotation), pure eq. 2, or pure PBVS
    position_gain: 2.2             # [0.0, 20.0] 1/s, PBVS translation gain towards r_ti (docs/algorithms.md B, D; 1 before 2026-12-24, C.5 "The defaults")
    ibvs_gain: 2.5                 # [0.0, 20.0] 1/s, IBVS lambda of eq. 2 (at zero error if adaptive)
    ibvs_gain_at_infinity: -1.0    # [-1.0, 20.0] 1/s, adaptive gain (ViSP vpAdaptiveGain) at large error; < 0 = constant gain
    ibvs_gain_slope: 0.0           # [0.0, 1000.0] d lambda / d |e|_inf at zero error (normalised image units), adaptive gain only
    feedforward: true              # eq. 2 target-velocity feed-forward v_p_hat from tracking/target_estimate
    translation_feedforward: true  # eq. 2's v_p_hat in the PBVS translation too, so a lattice moves with its target (false: the goal alone)
    feedforward_velocity_std: 0.07 # [0.0, 10.0] m/s, gate of the translation's v_p_hat by the estimate's velocity covariance: it is scaled by s^2 / (s^2 + trace(P_v) / 2) with s this (core.servo.feedforward_weight; 0 = off, the full v_p_hat of eq. 2; docs/algorithms.md D)
    initial_survey: true           # turn once round at max_yaw_rate at the start and face the nearest target seen (1/d^2), then the laws: a target behind the 90 deg camera is otherwise never seen (false = the paper's laws from the first tick; on since 2026-12-24, docs/algorithms.md C.5 "The defaults"; core.servo; D)
    survey_turn: odometry          # command | odometry: the survey's held bearing turns by the command (the robot's lag and overshoot missed) or by the odometry's yaw rate, so the survey faces its target (odometry since 2026-12-24 late: with the target assignment default seeds 1-10 all converge, 18.30-35.30 s; docs/algorithms.md D "Initial survey", C.6 "The survey's count")
    desired_range: 1.0             # [0.2, 10.0] m, target centre distance the pure IBVS servoes to (s_d); also v_d of the status
    bearing_gain: 2.5              # [0.0, 20.0] 1/s, PBVS turn rate per rad of target bearing
    max_yaw_rate: 2.0              # [0.0, 20.0] rad/s
    search_yaw_rate: 0.8           # [0.0, 20.0] rad/s, turning in place while searching
    margin_enter_px: 8.0           # [0.0, 1000.0] px, a feature this close to the border is at the margin
    margin_exit_px: 20.0           # [0.0, 1000.0] px, ... and inside again only beyond this (hysteresis)
    min_dwell_ticks: 5             # [0, 1000] ticks a mode is kept at least
    lost_after_ticks: 3            # [0, 1000] ticks without a detection before the feature counts as lost
    memory_ticks: 40               # [0, 100000] ticks a remembered bearing still counts as known
    depth_ir_std: 0.03             # [0.001, 10.0] m, depth observer: noise of the IR-based depth
    depth_radius_std_px: 0.3       # [0.001, 100.0] px, depth observer: noise of the apparent radius (size-based depth)
    depth_process_std: 0.1         # [0.0, 10.0] m/sqrt(s), depth observer: random walk of the depth prediction

/**/nekf_estimator:
  ros__parameters:
    filter: nekf                   # nekf | ekf: the neural-network EKF (paper §6, core.nekf) or the plain EKF (comparison runs)
    shadow_ekf: true               # with filter nekf: also run the plain EKF on the same inputs, on odom_ekf and tracking/target_estimate_ekf (never for control)
    wheel_radius: 0.04             # [0.001, 1.0] m, nominal (Table 1); the world's true value may differ
    wheel_distance: 0.135          # [0.001, 2.0] m, centre to wheel
    wheel_speed_std: 0.05          # [0.0, 10.0] rad/s, process noise of the wheel odometry
    target_accel_std: 0.3          # [0.0, 100.0] m/s^2, process noise of the constant-velocity target (wall bounces in the swarm)
    range_std: 0.05                # [0.0, 10.0] m, measurement noise of the target range
    bearing_std: 0.03              # [0.0, 3.2] rad, measurement noise of the target bearing
    lost_after: 2.0                # [0.0, 3600.0] s without a measurement before the target is re-initialised
    occluded_measurement: gate     # gate | coast | skip | inflate: a target measurement flagged partly occluded is gated as any other (a miss counts towards the re-initialisation), fused only inside the gate and otherwise coasted without counting a miss, never fused, or fused with R times occluded_noise_scale^2 (core.ekf; docs/algorithms.md E)
    occluded_noise_scale: 3.0      # [1.0, 100.0] with occluded_measurement inflate: the flagged measurement's noise std is this times range_std / bearing_std
    hidden: 8                      # [1, 64] NEKF: tanh units of each block (wheel, target) of the MLP's hidden layer
    weight_noise: 1.0e-8           # [0.0, 1.0] NEKF: Q_w, random-walk variance per second of each weight (times its prior variance)
    wheel_weight_std: 0.06         # [0.0, 10.0] NEKF: prior std of the wheel block's output weights (hidden layer: 0.1 of it)
    target_weight_std: 0.1         # [0.0, 10.0] NEKF: prior std of the target block's output weights (hidden layer: 0.1 of it)
    network_seed: 0                # [0, 1000000] NEKF: seed of the hidden layer's initial weights
    per_wheel_network: false       # NEKF: one wheel network per wheel (the swarm world's per-wheel mismatch); false = one shared by the three wheels
    per_target_network: false      # NEKF: one target-motion network per target class id, kept while another is followed; false = one shared by every target

/**/base_driver:
  ros__parameters:
    wheel_radius: 0.04             # [0.001, 1.0] m, nominal (Table 1)
    wheel_distance: 0.135          # [0.001, 2.0] m, centre to wheel
    max_wheel_speed: 20.0          # [0.1, 1000.0] rad/s, setpoints are scaled to respect it
    max_torque: 0.5                # [0.0, 100.0] N m, PID output saturation
    mass: 11.0                     # [0.1, 1000.0] kg, Table 1 (the feed-forward's model)
    inertia: 0.0176                # [0.0001, 100.0] kg m^2, Table 1
    wheel_friction: 0.002          # [0.0, 10.0] N m s/rad, viscous wheel friction the feed-forward compensates
    gain_scale: 0.005              # [0.0, 1.0] (rad/s^2 per unit PID output): Table 1 gains act on wheel acceleration
    feedforward: true              # inverse-dynamics feed-forward of setpoint changes (core.base_control)
    tick_rate: 20.0                # [0.1, 1000.0] Hz, assumed control period before two stamps are known
    kp: 500.0                      # [0.0, 100000.0] Table 1 proportional gain
    ki: 900.0                      # [0.0, 100000.0] Table 1 integral gain
    kd: 100.0                      # [0.0, 100000.0] Table 1 derivative gain
