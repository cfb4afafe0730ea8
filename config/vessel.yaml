# The paper's boat driven through the MAVLink vehicle bridge (scripts/run_sim.sh --plant mavlink uses this
# file unless --config is given; config/vehicle.yaml names it). Plant, gains and reference are the paper's
# (config/paper.yaml); the controller adds the robust options below, which are design choices beyond the
# paper (docs/core.md). They were chosen from `scripts/study.sh robustness` (docs/vehicle-bridge.md):
plant:
  system: boat_on_river
  m: 1.0
  I: 1.0
  m0: 0.1
  I0: 0.1
  stream: linear
  stream_c: 1.0
  input_matrix: paper
  q0: [-1.0, 0.0, 0.5]
  z0: [0.5, 0.5]
  z_dot0: [0.5, 0.5]
  integrator: rk4
controller:
  alpha1: 1.0
  alpha2: 2.0
  ks: 1.0
  k_lambda: 2.0
  gamma: 10.0
  theta_hat0: 1.0
  nominal_m: 1.0
  nominal_I: 1.0
  singularity_condition_max: 100.0
  # sgn(e2) of eq. (19) turns the loop delay into a limit cycle (‖e1‖ only 22x down at 20 ms) and
  # diverges at 50 ms; phi = 0.3 keeps ‖e1‖ 150x+ down over the whole 0-50 ms range. phi = 0.1 is 2x more
  # accurate up to 20 ms but loses the loop from 30 ms; phi = 1.0 costs 1.7x accuracy everywhere.
  boundary_layer: [0.3]
  # inside the layer |e2|_1 settles at 1e-2 to 2e-2 offline, but through the bridge (DDS, telemetry
  # and timing jitter) its median is 0.015-0.03 with a tail to 0.1 (90th percentile) and 0.2 (99th):
  # with delta = 0.03 Theta_hat kept creeping up on that tail (+21 % in 40 s). delta = 0.1 freezes it
  # except in real excursions and costs 3 % of accuracy offline (156x instead of 163x at 20 ms); the
  # transient (|e2|_1 ~ 2 at t = 0) is far above it.
  adaptation_dead_zone: 0.1
  # a hard bound on the gain: the study's runs need 1.3-1.8; 3 leaves margin and caps the relay
  # amplitude if a stalled link drives the error up
  theta_hat_max: 3.0
  leakage: 0.0              # not needed with the dead zone (it also pulls Theta_hat back, costing accuracy)
  # inside the thrusters' envelope (config/vehicle.yaml: 10 N each at 0.3 m): |tau1|/2 + |tau2|/0.6 <= 10 N
  # per thruster, so the controller saturates first and its anti-windup sees it. The paper needs 4.5 N, 1 N m.
  tau_limit: [10.0, 3.0]
reference:
  type: paper_sinusoid
  multiplier_d: [5.0]
  q_d0: [-1.0, 0.0, 0.7853981633974483]
run:
  duration: 20.0            # run_sim.sh --duration for longer missions (the study and the acceptance runs: 120 s)
  control_rate_hz: 50.0     # the telemetry rate of the link
  integrator_dt: 0.001
