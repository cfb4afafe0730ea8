# The one parameter schema of affine_nh (in the style of generate_parameter_library): every
# configuration key of RunConfig (`config`, the dotted names plant.*, controller.*, reference.*,
# run.*), every undotted node parameter (`node`) and the vehicle bridge's dotted parameters
# (`mavlink`: BridgeSettings; `vehicle`: VesselConfig, the vessel calibration the vehicle emulator
# uses too) is declared here once. Read by affine_nh_core.schema; RunConfig's, BridgeSettings' and
# VesselConfig's defaults, their simple checks (type, range, choices) and their messages, the ROS
# parameter descriptors and the table in docs/interfaces.md come from it.
#
# Fields of every entry:
#   type         float | int | bool | string | float_list
#   unit         SI unit ('' = none)
#   description  what it means (one line)
#   default      the value of config/paper.yaml (the paper's Section 4); node parameters may give
#                {from: KEY} (the value of that key) or {NODE: value, ...} (per node); vehicle.*:
#                config/vehicle.yaml's (a vehicle_config file given to the bridge replaces it)
#   range        '> 0.5', '>= 0' or '[0, 1]' (closed); for a float_list each element; null = none
#   choices      allowed strings, or {plant.system value: [...]} (choices depending on it); null = none
#   read_only    false: the controller applies a change at run time; true: fixed for a run
#   reason       why the bound is what it is (shown in the error message); null = none given
# Optional fields:
#   message      the error text before ', got VALUE' when it is not 'must be RANGE (REASON)' (or,
#                for choices, 'must be one of (CHOICES)')
#   check        code: the range is checked in code (config.py with the key's length or other keys;
#                mavlink.url by mavlink_link.check_mavlink_url)
#   also         a further accepted form besides the choices (shown in the message)
#   nodes        node, mavlink and vehicle parameters: the nodes (and programs) that declare it
# mavlink.* and vehicle.* numbers must also be finite (an inf or nan gets the range's message).
config:
  plant.system:
    type: string
    unit: ''
    description: 'system model: boat_on_river | wheeled_robot | file:PATH (a system file, docs/systems.md)'
    default: boat_on_river
    range: null
    choices: [boat_on_river, wheeled_robot]
    also: file:PATH (a system file)
    read_only: true
    reason: null
  plant.m:
    type: float
    unit: kg
    description: mass m of the vehicle (true plant m + m0)
    default: 1.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  plant.I:
    type: float
    unit: kg m^2
    description: yaw inertia I of the vehicle (true plant I + I0)
    default: 1.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  plant.m0:
    type: float
    unit: kg
    description: payload mass m0, unknown to the controller (the uncertainty)
    default: 0.1
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
  plant.I0:
    type: float
    unit: kg m^2
    description: payload inertia I0, unknown to the controller
    default: 0.1
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
  plant.stream:
    type: string
    unit: ''
    description: 'boat: stream profile C(x): linear (c x) | uniform (c) | parabolic (peak c)'
    default: linear
    range: null
    choices: [linear, uniform, parabolic]
    read_only: true
    reason: null
  plant.stream_c:
    type: float
    unit: 1/s or m/s
    description: 'boat: stream constant c (linear: 1/s; uniform, parabolic: m/s)'
    default: 1.0
    range: null
    choices: null
    read_only: true
    reason: null
  plant.river_width:
    type: float
    unit: m
    description: 'parabolic stream: banks at x = 0 and x = river_width'
    default: 10.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  plant.input_matrix:
    type: string
    unit: ''
    description: 'B: boat paper | heading (B = S); wheeled_robot differential_drive | heading'
    default: paper
    range: null
    choices: {boat_on_river: [paper, heading], wheeled_robot: [differential_drive, heading]}
    read_only: true
    reason: null
  plant.wheel_radius:
    type: float
    unit: m
    description: wheeled_robot wheel radius
    default: 0.1
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  plant.axle_half_width:
    type: float
    unit: m
    description: wheeled_robot half axle width
    default: 0.25
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  plant.q0:
    type: float_list
    unit: m, rad
    description: 'initial configuration q(0), n values (boat: [y m, x m, theta rad]); theta(0) = z0[1]'
    default: [-1.0, 0.0, 0.5]
    range: null
    choices: null
    read_only: true
    reason: null
  plant.z0:
    type: float_list
    unit: m, rad
    description: 'initial internal state z(0), n - m values (boat: [s m, theta rad]); z0[1] = q0[2]'
    default: [0.5, 0.5]
    range: null
    choices: null
    read_only: true
    reason: null
  plant.z_dot0:
    type: float_list
    unit: m/s, rad/s
    description: initial z'(0), n - m values
    default: [0.5, 0.5]
    range: null
    choices: null
    read_only: true
    reason: null
  plant.integrator:
    type: string
    unit: ''
    description: 'plant integrator: rk4 (fixed step, zero-order hold tau) | scipy (solve_ivp DOP853)'
    default: rk4
    range: null
    choices: [rk4, scipy]
    read_only: true
    reason: null
  plant.tau_limit:
    type: float_list
    unit: N, N m
    description: 'the vehicle''s own saturation of tau, per input or one for all; 0 = none (real_loop.py)'
    default: [0.0]
    range: '>= 0'
    choices: null
    check: code
    read_only: true
    reason: null
  plant.actuator_time_constant:
    type: float
    unit: s
    description: first-order lag of the applied tau; 0 = none (real_loop.py)
    default: 0.0
    range: '>= 0'
    choices: null
    message: must be >= 0 s
    read_only: true
    reason: null
  controller.alpha1:
    type: float
    unit: 1/s
    description: alpha1 of e2 = e1' + alpha1 e1, eq. (13)
    default: 1.0
    range: '> 0.5'
    choices: null
    read_only: false
    reason: proof of Theorem 1
  controller.alpha2:
    type: float
    unit: 1/s
    description: alpha2 of rho = e2' + alpha2 e2, eq. (13)
    default: 2.0
    range: '> 1'
    choices: null
    read_only: false
    reason: proof of Theorem 1
  controller.ks:
    type: float
    unit: ''
    description: ks of eq. (15), (19)
    default: 1.0
    range: '> 0'
    choices: null
    read_only: false
    reason: proof of Theorem 1
  controller.k_lambda:
    type: float
    unit: ''
    description: k_lambda of lambda_c = lambda_d - k_lambda e_lambda, eq. (15)
    default: 2.0
    range: '>= 0'
    choices: null
    read_only: false
    reason: null
  controller.gamma:
    type: float
    unit: ''
    description: gamma, adaptation gain of eq. (20)
    default: 10.0
    range: '> 0'
    choices: null
    read_only: false
    reason: adaptation rate 1/gamma, eq. 20
  controller.theta_hat0:
    type: float
    unit: ''
    description: Theta_hat(0) of eq. (20); a change takes effect at the next ~/reset
    default: 1.0
    range: '>= 0'
    choices: null
    read_only: false
    reason: estimate of a positive bound
  controller.nominal_m:
    type: float
    unit: kg
    description: mass of the controller's nominal model
    default: 1.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  controller.nominal_I:
    type: float
    unit: kg m^2
    description: inertia of the controller's nominal model
    default: 1.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  controller.singularity_condition_max:
    type: float
    unit: ''
    description: cond(S^T B) above which tau = 0 and status singular (SingularInputMatrixError offline)
    default: 100.0
    range: '> 1'
    choices: null
    read_only: true
    reason: null
  controller.boundary_layer:
    type: float_list
    unit: ''
    description: phi of sat(e2/phi) in place of sgn(e2) in eq. (19), per e2 component or one; 0 = sgn (the paper)
    default: [0.0]
    range: '>= 0'
    choices: null
    check: code
    read_only: false
    reason: null
  controller.adaptation_dead_zone:
    type: float
    unit: ''
    description: 'delta: Theta_hat frozen while |e2|_1 < delta; 0 = off'
    default: 0.0
    range: '>= 0'
    choices: null
    message: must be finite numbers >= 0
    read_only: false
    reason: null
  controller.theta_hat_max:
    type: float
    unit: ''
    description: projection of Theta_hat onto [0, theta_hat_max], >= theta_hat0; 0 = off
    default: 0.0
    range: '>= 0'
    choices: null
    message: must be finite numbers >= 0
    read_only: false
    reason: null
  controller.leakage:
    type: float
    unit: 1/s
    description: 'sigma: Theta_hat'' += -sigma (Theta_hat - theta_hat0); 0 = off; < control_rate_hz'
    default: 0.0
    range: '>= 0'
    choices: null
    message: must be finite numbers >= 0
    read_only: false
    reason: null
  controller.tau_limit:
    type: float_list
    unit: N, N m
    description: '|tau_i| <= limit_i with anti-windup of the mu integral (19), per input or one; 0 = none'
    default: [0.0]
    range: '>= 0'
    choices: null
    check: code
    read_only: true
    reason: null
  reference.type:
    type: string
    unit: ''
    description: 'reference z_d(t): paper_sinusoid | sinusoid | constant | quintic'
    default: paper_sinusoid
    range: null
    choices: [paper_sinusoid, sinusoid, constant, quintic]
    read_only: true
    reason: null
  reference.multiplier_d:
    type: float_list
    unit: N
    description: desired multiplier lambda_d, m values
    default: [5.0]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.q_d0:
    type: float_list
    unit: m, rad
    description: start of the desired path q_d of eq. (7), n values; q_d0[2] = z_d(0)[1]
    default: [-1.0, 0.0, 0.7853981633974483]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.offset:
    type: float_list
    unit: m, rad
    description: 'sinusoid: z_d = offset + slope t + amplitude sin(omega t + phase), n - m values'
    default: [2.0, 0.7853981633974483]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.slope:
    type: float_list
    unit: m/s, rad/s
    description: 'sinusoid: slope of z_d, n - m values'
    default: [0.0, 0.0]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.amplitude:
    type: float_list
    unit: m, rad
    description: 'sinusoid: amplitude of z_d, n - m values'
    default: [1.4142135623730951, 0.0]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.omega:
    type: float_list
    unit: rad/s
    description: 'sinusoid: angular frequency of z_d, n - m values'
    default: [1.0, 1.0]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.phase:
    type: float_list
    unit: rad
    description: 'sinusoid: phase of z_d, n - m values'
    default: [0.0, 0.0]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.z_d:
    type: float_list
    unit: m, rad
    description: 'constant: z_d, n - m values'
    default: [2.0, 0.7853981633974483]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.z_start:
    type: float_list
    unit: m, rad
    description: 'quintic: rest-to-rest from z_start at t_start, n - m values'
    default: [0.0, 0.7853981633974483]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.z_end:
    type: float_list
    unit: m, rad
    description: 'quintic: to z_end at t_end, n - m values'
    default: [5.0, 0.7853981633974483]
    range: null
    choices: null
    read_only: true
    reason: null
  reference.t_start:
    type: float
    unit: s
    description: 'quintic: start of the motion'
    default: 0.0
    range: null
    choices: null
    read_only: true
    reason: null
  reference.t_end:
    type: float
    unit: s
    description: 'quintic: end of the motion; > t_start'
    default: 10.0
    range: null
    choices: null
    read_only: true
    reason: null
  run.duration:
    type: float
    unit: s
    description: length of a run (the plant stops there)
    default: 20.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  run.control_rate_hz:
    type: float
    unit: Hz
    description: control rate 1/Ts (controller timer; lock-step period)
    default: 1000.0
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  run.integrator_dt:
    type: float
    unit: s
    description: fixed RK4 substep of the plant; must divide 1/control_rate_hz
    default: 0.001
    range: '> 0'
    choices: null
    read_only: true
    reason: null
  run.actuation_delay:
    type: float
    unit: s
    description: tau applied this much later by the plant; a whole number of run.integrator_dt (real_loop.py)
    default: 0.0
    range: '>= 0'
    choices: null
    check: code
    read_only: true
    reason: null
  run.measurement_noise:
    type: float_list
    unit: m, rad, m/s, rad/s
    description: std of the measured q then q' (2n values, or one for all); needs run.seed
    default: [0.0]
    range: '>= 0'
    choices: null
    check: code
    read_only: true
    reason: null
  run.seed:
    type: int
    unit: ''
    description: seed of run.measurement_noise (an integer >= 0, required with noise; -1 = unset)
    default: -1
    range: null
    choices: null
    read_only: true
    reason: null
node:
  config_file:
    type: string
    unit: ''
    description: YAML configuration of affine_nh_core ('' = the repository's config/paper.yaml)
    default: ''
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, controller_node, trajectory_node, vehicle_bridge]
  scenario:
    type: string
    unit: ''
    description: named scenario of affine_nh_core (paper, wheeled_robot, ...); with no config_file it replaces config/paper.yaml, with one the file applies on top of it
    default: ''
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, controller_node, trajectory_node, vehicle_bridge]
  mode:
    type: string
    unit: ''
    description: lockstep | realtime
    default: lockstep
    range: null
    choices: [lockstep, realtime]
    read_only: true
    reason: null
    nodes: [plant_node, controller_node, trajectory_node]
  realtime_priority:
    type: int
    unit: ''
    description: SCHED_FIFO priority of the process's threads (1-99; 0 = normal scheduling)
    default: 0
    range: '[0, 99]'
    choices: null
    read_only: true
    reason: SCHED_FIFO priorities are 1-99
    nodes: [plant_node, controller_node, trajectory_node]
  cpu_affinity:
    type: string
    unit: ''
    description: CPUs to pin the process's threads to, comma-separated ('' = unchanged)
    default: ''
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, controller_node, trajectory_node]
  frame_id:
    type: string
    unit: ''
    description: {plant_node: 'world frame of state, pose and odom', vehicle_bridge: 'world frame of state, pose and odom', trajectory_node: frame of desired_path and references}
    default: world
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, trajectory_node, vehicle_bridge]
  child_frame_id:
    type: string
    unit: ''
    description: body frame of odom
    default: base_link
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, vehicle_bridge]
  stop_at_duration:
    type: bool
    unit: ''
    description: {plant_node: exit 0 when run.duration of simulated time has passed, vehicle_bridge: 'exit 0 when run.duration s have passed since the first state (scripts/run_sim.sh --plant mavlink), after neutral thrust and a disarm (its deactivate)'}
    default: {plant_node: true, vehicle_bridge: false}
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node, vehicle_bridge]
  plant_rate_hz:
    type: float
    unit: Hz
    description: 'Hz, realtime: integration timer (each tick advances 1/plant_rate_hz s)'
    default: {from: run.control_rate_hz}
    range: '>= 0.001'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [plant_node]
  state_rate_hz:
    type: float
    unit: Hz
    description: 'Hz, realtime: state publication rate (plant_rate_hz / state_rate_hz must be an integer)'
    default: {from: plant_rate_hz}
    range: '>= 0.001'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [plant_node]
  pose_rate_hz:
    type: float
    unit: Hz
    description: Hz of simulated time, pose and odom publication rate (0 = off)
    default: 50.0
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node]
  command_timeout:
    type: float
    unit: s
    description: 's, realtime: zero tau when no ControlInput came for this long'
    default: 0.1
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node]
  lockstep_retry_period:
    type: float
    unit: s
    description: 's, lockstep: re-publish /clock and the state when no ControlInput answered for this long'
    default: 0.5
    range: '>= 0.001'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [plant_node]
  lockstep_answer_timeout:
    type: float
    unit: s
    description: 's, lockstep: end the run (exit 1) when no ControlInput answered the current state for this long (a controller that hangs or was stopped); 0 = wait for ever'
    default: 30.0
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node]
  wait_for_recorder:
    type: bool
    unit: ''
    description: start only once a recorder (affine_nh_bag_nodes recorder_node) also subscribes to state, pose, odom and /clock, so a bag holds the run from t = 0
    default: false
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node]
  wait_for_trajectory:
    type: bool
    unit: ''
    description: 'realtime: start only once trajectory_node publishes reference and its subscription to state matched too (its reference starts at the first state it receives: one that matched late started late); after 10 s more than the controller, start without it, saying so'
    default: false
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [plant_node]
  state_timeout:
    type: float
    unit: s
    description: 's, realtime: a state older than this gives tau = 0, status stale'
    default: 0.05
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
    nodes: [controller_node]
  reference_timeout:
    type: float
    unit: s
    description: 's, realtime: a reference older than this gives tau = 0, status stale'
    default: 0.05
    range: '>= 0'
    choices: null
    read_only: true
    reason: null
    nodes: [controller_node]
  trigger:
    type: string
    unit: ''
    description: 'realtime: ''timer'' computes at the tick of the fixed-rate timer; ''arrival'' once per timer period, on the first new state in it or at the tick when none came; ''state'' once per new state (telemetry-paced vehicles)'
    default: timer
    range: null
    choices: [timer, arrival, state]
    read_only: true
    reason: null
    nodes: [controller_node]
  timer_phase:
    type: float
    unit: periods
    description: 'realtime: timer offset from the wall-clock grid of the period, as a fraction of it (the plant samples at phase 0); with trigger ''arrival'' the deadline of a period''s state'
    default: 0.5
    range: '[0, 1]'
    choices: null
    read_only: true
    reason: a fraction of the period
    nodes: [controller_node]
  log_period:
    type: float
    unit: s
    description: s of controller time between progress lines (0 = off)
    default: 1.0
    range: '[0, 1e9]'
    choices: null
    read_only: true
    reason: int64 ns of the node clock
    nodes: [controller_node]
  publish_rate_hz:
    type: float
    unit: Hz
    description: 'Hz, realtime: Reference publication rate'
    default: {from: run.control_rate_hz}
    range: '>= 0.001'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [trajectory_node]
  path_rate_hz:
    type: float
    unit: Hz
    description: Hz of trajectory time, pose density of the desired_path
    default: 20.0
    range: '>= 0.001'
    choices: null
    read_only: true
    reason: a sampling period
    nodes: [trajectory_node]
  start_on_first_state:
    type: bool
    unit: ''
    description: 'realtime: t = 0 of the reference is the stamp of the first state'
    default: true
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [trajectory_node]
  run_nodes:
    type: string
    unit: ''
    description: 'node names of this run, comma-separated ('''' = not watched): an endpoint of any other node on the suite''s topics stops the run (exit 1)'
    default: ''
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [trajectory_node]
  status_rate_hz:
    type: float
    unit: Hz
    description: Hz, bridge_status while no command is sent
    default: 10.0
    range: '>= 0.1'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [vehicle_bridge]
  vehicle_config:
    type: string
    unit: ''
    description: YAML with a `vehicle:` section ('' = the repository's config/vehicle.yaml)
    default: ''
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [vehicle_bridge]
mavlink:
  mavlink.url:
    type: string
    unit: ''
    description: 'MAVLink endpoint: udpin:HOST:PORT | udpout:HOST:PORT | tcp:HOST:PORT | /dev/tty...[,BAUD]'
    default: udpin:127.0.0.1:14650
    range: null
    choices: null
    check: code
    read_only: true
    reason: 'a URL that can never work exits 2 at start-up (malformed, unknown scheme, port outside 1..65535, a listening host not of this machine); one that may work later is retried every reconnect_period'
    nodes: [vehicle_bridge]
  mavlink.command_rate_hz:
    type: float
    unit: Hz
    description: Hz, minimum command rate (one command per new state besides)
    default: 50.0
    range: '>= 0.1'
    choices: null
    read_only: true
    reason: a timer period
    nodes: [vehicle_bridge]
  mavlink.command_message:
    type: string
    unit: ''
    description: 'MAVLink command: manual_control (MANUAL_CONTROL x, r; the autopilot mixes) | rc_override (RC_CHANNELS_OVERRIDE, throttle channel 3, steering 1)'
    default: manual_control
    range: null
    choices: [manual_control, rc_override]
    read_only: true
    reason: null
    nodes: [vehicle_bridge]
  mavlink.arm:
    type: bool
    unit: ''
    description: send MAV_CMD_COMPONENT_ARM_DISARM(arm) while the vehicle is disarmed (default never)
    default: false
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [vehicle_bridge]
  mavlink.target_system:
    type: int
    unit: ''
    description: MAVLink system id of the vehicle (messages of other systems are ignored)
    default: 1
    range: '[1, 255]'
    choices: null
    message: must be in 1..255
    read_only: true
    reason: a MAVLink system id is one byte, 0 is broadcast
    nodes: [vehicle_bridge]
  mavlink.target_component:
    type: int
    unit: ''
    description: MAVLink component id of the autopilot
    default: 1
    range: '[0, 255]'
    choices: null
    message: must be in 0..255
    read_only: true
    reason: a MAVLink component id is one byte
    nodes: [vehicle_bridge]
  mavlink.source_system:
    type: int
    unit: ''
    description: MAVLink system id of this bridge (a GCS)
    default: 255
    range: '[1, 255]'
    choices: null
    message: must be in 1..255
    read_only: true
    reason: a MAVLink system id is one byte, 0 is broadcast
    nodes: [vehicle_bridge]
  mavlink.source_component:
    type: int
    unit: ''
    description: MAVLink component id of this bridge (190 = MAV_COMP_ID_MISSIONPLANNER, a GCS)
    default: 190
    range: '[0, 255]'
    choices: null
    message: must be in 0..255
    read_only: true
    reason: a MAVLink component id is one byte
    nodes: [vehicle_bridge]
  mavlink.heartbeat_timeout:
    type: float
    unit: s
    description: s without a vehicle HEARTBEAT -> link lost
    default: 3.0
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would call the link lost at every heartbeat
    nodes: [vehicle_bridge]
  mavlink.telemetry_timeout:
    type: float
    unit: s
    description: s without telemetry -> link lost (a longer gap in vehicle time restarts the z integral)
    default: 0.5
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would call the link lost at every sample
    nodes: [vehicle_bridge]
  mavlink.command_timeout:
    type: float
    unit: s
    description: s without a fresh ControlInput -> neutral thrust
    default: 0.25
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would make every ControlInput stale
    nodes: [vehicle_bridge]
  mavlink.telemetry_source:
    type: string
    unit: ''
    description: 'auto (ODOMETRY once the vehicle sends it, else LOCAL_POSITION_NED + ATTITUDE) | local_position | odometry'
    default: auto
    range: null
    choices: [auto, local_position, odometry]
    read_only: true
    reason: null
    nodes: [vehicle_bridge]
  mavlink.max_time_skew:
    type: float
    unit: s
    description: s, max time between the LOCAL_POSITION_NED and the ATTITUDE of a pair
    default: 0.01
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would pair only messages of the same millisecond
    nodes: [vehicle_bridge]
  mavlink.max_time_jump:
    type: float
    unit: s
    description: s, vehicle time jumps beyond this re-anchor the clock (a reboot); smaller steps back are out of order
    default: 1.0
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would re-anchor the clock at every sample
    nodes: [vehicle_bridge]
  mavlink.reconnect_period:
    type: float
    unit: s
    description: s between attempts to open the URL
    default: 2.0
    range: '> 0'
    choices: null
    message: must be > 0
    read_only: true
    reason: 0 would retry without pause
    nodes: [vehicle_bridge]
vehicle:
  vehicle.origin_north:
    type: float
    unit: m
    description: river origin (y = x = 0) in the autopilot's local NED frame, north
    default: 0.0
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.origin_east:
    type: float
    unit: m
    description: river origin (y = x = 0) in the autopilot's local NED frame, east
    default: 0.0
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.downstream_bearing_deg:
    type: float
    unit: deg
    description: bearing b of the downstream (+y) axis, degrees clockwise from north
    default: 0.0
    range: null
    choices: null
    read_only: true
    reason: null
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.across:
    type: string
    unit: ''
    description: '+x points to the starboard (right, b + 90 deg) or port (left, b - 90 deg) side of an observer looking downstream'
    default: starboard
    range: null
    choices: [starboard, port]
    message: must be 'starboard' or 'port'
    read_only: true
    reason: null
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.half_beam:
    type: float
    unit: m
    description: lateral offset of each thruster from the centre line (N = half_beam (T_port - T_starboard))
    default: 0.3
    range: '> 0'
    choices: null
    message: must be > 0 m
    read_only: true
    reason: the allocation divides the yaw moment by it
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.thrust_curve:
    type: string
    unit: ''
    description: 'normalized command u -> thrust: linear (T = u F) | quadratic (T = u |u| F, a fixed-pitch propeller)'
    default: linear
    range: null
    choices: [linear, quadratic]
    read_only: true
    reason: null
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.max_forward_thrust:
    type: float
    unit: N
    description: thrust of one thruster at full forward command
    default: 10.0
    range: '> 0'
    choices: null
    message: must be > 0 N
    read_only: true
    reason: the thrust curve divides by it
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.max_reverse_thrust:
    type: float
    unit: N
    description: thrust of one thruster at full reverse command (magnitude)
    default: 10.0
    range: '> 0'
    choices: null
    message: must be > 0 N
    read_only: true
    reason: the thrust curve divides by it
    nodes: [vehicle_bridge, vehicle_emulator]
  vehicle.thrust_rate_limit:
    type: float
    unit: N/s
    description: rate limit of each thruster's commanded thrust
    default: 200.0
    range: '> 0'
    choices: null
    message: must be > 0 N/s
    read_only: true
    reason: 0 would hold the thrust at 0
    nodes: [vehicle_bridge, vehicle_emulator]
