plant:
  system: file:test/systems/sled_with_heave.yaml
  q0: [0.0, 0.0, 0.4, 0.1]
  z0: [0.5, 0.4, 0.1]
  z_dot0: [0.0, 0.0, 0.0]
controller:
  ks: 5.0
reference:
  type: sinusoid
  offset: [0.0, 0.0, 0.0]
  slope: [0.4, 0.0, 0.0]
  amplitude: [0.0, 0.6, 0.05]
  omega: [1.0, 0.5, 2.0]
  phase: [0.0, 0.0, 0.0]
  multiplier_d: [0.0]
  q_d0: [0.0, 0.0, 0.0, 0.0]
run:
  duration: 20.0
