# The differential-drive wheeled mobile robot (the classical constraint A = 0, the paper's Remark 1),
# written as equations (affine_nh system file; see docs/systems.md).  q = [x, y, theta].
format: affine_nh_system/1
name: wheeled_robot
description: differential-drive robot with an unknown payload; no side slip of the wheels
coordinates:
  - {name: x, unit: m}
  - {name: y, unit: m}
  - {name: theta, unit: rad}
parameters:
  mass:    {value: 11.0, nominal: 10.0, unit: kg, description: m + m0}
  inertia: {value: 1.1, nominal: 1.0, unit: kg m^2, description: I + I0}
  rw:      {value: 0.1, unit: m, description: wheel radius}
  R:       {value: 0.25, unit: m, description: half axle width}
kinetic_energy: mass/2 * (x_dot**2 + y_dot**2) + inertia/2 * theta_dot**2
constraints:
  - sin(theta)*x_dot - cos(theta)*y_dot = 0
multipliers:
  - {name: lambda, unit: N}
inputs:
  - {name: tau_right, unit: N m}
  - {name: tau_left, unit: N m}
input_matrix:            # wheel torques
  - [cos(theta)/rw, cos(theta)/rw]
  - [sin(theta)/rw, sin(theta)/rw]
  - [R/rw, -R/rw]
z:
  names: [s, theta]      # s: arc length travelled
  units: [m, rad]
  S:
    - [cos(theta), 0]
    - [sin(theta), 0]
    - [0, 1]
