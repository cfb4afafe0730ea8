# Section 4 of the paper: a boat with payload on a running river, C(x) = x.
# q = [y, x, theta] (y downstream, x across), z = [s, theta].  The paper gives z(0) = z'(0) =
# [0.5, 0.5], hence theta(0) = 0.5; it gives no y(0), x(0) (they do not enter the z dynamics):
# we take q(0) = [-1, 0, 0.5], next to the desired start q_d(0) = [-1, 0, pi/4].
plant:
  system: boat_on_river
  m: 1.0              # kg
  I: 1.0              # kg m^2
  m0: 0.1             # kg, payload unknown to the controller
  I0: 0.1             # kg m^2
  stream: linear      # C(x) = stream_c * x
  stream_c: 1.0       # 1/s
  input_matrix: paper # B = [[cos th, 0], [sin th, 0], [0, 1]]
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
  nominal_m: 1.0      # the controller's model: m = I = 1, no payload
  nominal_I: 1.0
  singularity_condition_max: 100.0
reference:
  type: paper_sinusoid          # z_d = [sqrt(2) sin t + 2, pi/4]
  multiplier_d: [5.0]           # lambda_d = 5
  q_d0: [-1.0, 0.0, 0.7853981633974483]   # q_d = [sin t - cos t, sin t, pi/4]
run:
  duration: 20.0        # s
  control_rate_hz: 1000.0
  integrator_dt: 0.001  # s
