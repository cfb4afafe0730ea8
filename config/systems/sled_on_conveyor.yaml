# A knife-edge sled on an inclined conveyor belt (affine_nh system file; see docs/systems.md).
# q = [x, y, theta] in the ground frame: x along the belt's motion, y up the incline, theta the blade's
# heading.  The blade touches the belt at distance d behind the centre of mass, and that contact point
# cannot slip across the blade relative to the belt, which moves at speed v along x:
#     -sin(th) (x' + d sin(th) th' - v) + cos(th) (y' - d cos(th) th') = 0
# i.e. J^T = [sin th, -cos th, d], A = v sin th: an affine constraint (A = 0 only when v = 0).
format: affine_nh_system/1
name: sled_on_conveyor
description: knife-edge sled on an inclined conveyor belt moving at speed v; payload mass unknown
coordinates:
  - {name: x, unit: m}
  - {name: y, unit: m}
  - {name: theta, unit: rad}
parameters:
  mass:    {value: 2.3, nominal: 2.0, unit: kg, description: "sled + payload (the controller believes 2.0)"}
  inertia: {value: 0.25, nominal: 0.2, unit: kg m^2, description: yaw inertia about the centre of mass}
  d:       {value: 0.3, unit: m, description: blade contact point behind the centre of mass}
  v:       {value: 0.5, unit: m/s, description: belt speed along x}
  g:       {value: 9.81, unit: m/s^2}
  alpha:   {value: 0.1, unit: rad, description: incline of the belt (y uphill)}
kinetic_energy: mass/2 * (x_dot**2 + y_dot**2) + inertia/2 * theta_dot**2
potential_energy: mass * g * sin(alpha) * y
constraints:
  - sin(theta)*x_dot - cos(theta)*y_dot + d*theta_dot = v*sin(theta)
multipliers:
  - {name: lambda, unit: N}
inputs:
  - {name: thrust, unit: N}
  - {name: yaw_moment, unit: N m}
input_matrix:          # thrust along the blade at the centre of mass, and a yaw moment
  - [cos(theta), 0]
  - [sin(theta), 0]
  - [0, 1]
z:
  names: [s, theta]    # s: distance the contact point travels along the blade, relative to the belt
  units: [m, rad]
  S:
    - [cos(theta), -d*sin(theta)]
    - [sin(theta), d*cos(theta)]
    - [0, 1]
eta: [v, 0, 0]         # at z' = 0 the sled rides with the belt
