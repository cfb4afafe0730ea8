plant:
  system: file:test/systems/rolling_disk_on_conveyor.yaml
  q0: [0.0, 0.0, 0.2, 0.3]
  z0: [0.3, 0.2]
  z_dot0: [0.0, 0.0]
controller:
  ks: 5.0
reference:
  type: sinusoid
  offset: [0.0, 0.0]
  slope: [2.0, 0.0]
  amplitude: [0.0, 0.5]
  omega: [1.0, 0.5]
  phase: [0.0, 0.0]
  multiplier_d: [0.0, 0.0]
  q_d0: [0.0, 0.0, 0.0, 0.0]
run:
  duration: 20.0
