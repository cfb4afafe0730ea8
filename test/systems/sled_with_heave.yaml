# Test system with r = n - m = 3 (batch and controller beyond 2 x 2): the sled on a conveyor
# (config/systems/sled_on_conveyor.yaml) carrying a mass h on a vertical spring, driven by a force.
format: affine_nh_system/1
name: sled_with_heave
description: knife-edge sled on an inclined conveyor belt moving at speed v; payload mass unknown
coordinates:
  - {name: x, unit: m}
  - {name: y, unit: m}
  - {name: theta, unit: rad}
  - {name: h, unit: m}
parameters:
  mass:    {value: 2.3, nominal: 2.0, unit: kg, description: "sled + payload (the controller believes 2.0)"}
  inertia: {value: 0.25, nominal: 0.2, unit: kg m^2, description: yaw inertia about the centre of mass}
  d:       {value: 0.3, unit: m, description: blade contact point behind the centre of mass}
  v:       {value: 0.5, unit: m/s, description: belt speed along x}
  g:       {value: 9.81, unit: m/s^2}
  alpha:   {value: 0.1, unit: rad, description: incline of the belt (y uphill)}
  mh:      {value: 0.6, nominal: 0.5, unit: kg}
  kh:      {value: 40.0, nominal: 35.0, unit: N/m}
kinetic_energy: mass/2 * (x_dot**2 + y_dot**2) + inertia/2 * theta_dot**2 + mh/2 * h_dot**2
potential_energy: mass * g * sin(alpha) * y + kh/2 * h**2
constraints:
  - sin(theta)*x_dot - cos(theta)*y_dot + d*theta_dot = v*sin(theta)
multipliers:
  - {name: lambda, unit: N}
inputs:
  - {name: thrust, unit: N}
  - {name: yaw_moment, unit: N m}
  - {name: heave_force, unit: N}
input_matrix:          # thrust along the blade at the centre of mass, and a yaw moment
  - [cos(theta), 0, 0]
  - [sin(theta), 0, 0]
  - [0, 1, 0]
  - [0, 0, 1]
z:
  names: [s, theta, h]
  units: [m, rad, m]
  S:
    - [cos(theta), -d*sin(theta), 0]
    - [sin(theta), d*cos(theta), 0]
    - [0, 1, 0]
    - [0, 0, 1]
eta: [v, 0, 0, 0]
