# The knife-edge sled on an inclined conveyor (config/systems/sled_on_conveyor.yaml): the sled
# travels along its blade at 0.4 m/s relative to the belt while weaving, theta_d = 0.6 sin(0.5 t),
# starting 0.5 m and 0.4 rad off the reference.  The controller's nominal model has the wrong mass
# (2.0 for 2.3 kg) and inertia, so it also misjudges the gravity term of the incline.
# Gains: Routh on m s^3 + (ks+1)(s^2 + (a1+a2) s + a1 a2) needs ks > m a1 a2/(a1+a2) - 1 = 0.53;
# ks = 5 gives a wide margin.
plant:
  system: file:config/systems/sled_on_conveyor.yaml
  q0: [0.0, 0.0, 0.4]
  z0: [0.5, 0.4]
  z_dot0: [0.0, 0.0]
  integrator: rk4
controller:
  alpha1: 1.0
  alpha2: 2.0
  ks: 5.0
  k_lambda: 2.0
  gamma: 10.0
  theta_hat0: 1.0
  singularity_condition_max: 100.0
reference:
  type: sinusoid                # z_d = offset + slope t + amplitude sin(omega t + phase)
  offset: [0.0, 0.0]
  slope: [0.4, 0.0]
  amplitude: [0.0, 0.6]
  omega: [1.0, 0.5]
  phase: [0.0, 0.0]
  multiplier_d: [0.0]
  q_d0: [0.0, 0.0, 0.0]
run:
  duration: 20.0
  control_rate_hz: 1000.0
  integrator_dt: 0.001
