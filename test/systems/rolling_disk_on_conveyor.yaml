# Test system with other n and m than the shipped ones (n = 4, m = 2): a vertical disk rolling without
# slipping on an inclined conveyor belt that moves at speed v along x.  q = [x, y, theta, phi]: the
# contact point, the heading and the wheel's rotation angle.  z = [phi, theta] from the coordinates.
format: affine_nh_system/1
name: rolling_disk_on_conveyor
coordinates:
  - {name: x, unit: m}
  - {name: y, unit: m}
  - {name: theta, unit: rad}
  - {name: phi, unit: rad}
parameters:
  mass:   {value: 1.2, nominal: 1.0, unit: kg}
  I_yaw:  {value: 0.06, nominal: 0.05, unit: kg m^2}
  I_spin: {value: 0.12, nominal: 0.1, unit: kg m^2}
  rho:    {value: 0.3, unit: m}
  v:      {value: 0.4, unit: m/s}
  g:      {value: 9.81, unit: m/s^2}
  alpha:  {value: 0.05, unit: rad}
kinetic_energy: mass/2*(x_dot**2 + y_dot**2) + I_yaw/2*theta_dot**2 + I_spin/2*phi_dot**2
potential_energy: mass*g*sin(alpha)*y
constraints:       # rolling without slip relative to the belt
  - x_dot - rho*cos(theta)*phi_dot = v
  - y_dot - rho*sin(theta)*phi_dot = 0
multipliers: [lambda_x, lambda_y]
inputs:
  - {name: spin_torque, unit: N m}
  - {name: yaw_torque, unit: N m}
input_matrix:
  - [0, 0]
  - [0, 0]
  - [0, 1]
  - [1, 0]
z:
  coordinates: [phi, theta]
