# The boat on a running river of the paper's Section 4, written as equations (affine_nh system file;
# see docs/systems.md).  q = [y, x, theta]: y downstream, x across the river, theta the heading.
# The stream C(x) = c x pushes the water, and the boat cannot slip sideways relative to the water.
format: affine_nh_system/1
name: boat_on_river
description: boat with an unknown payload on a river with the linear stream C(x) = c x (paper, Section 4)
coordinates:
  - {name: y, unit: m}
  - {name: x, unit: m}
  - {name: theta, unit: rad}
parameters:
  mass:    {value: 1.1, nominal: 1.0, unit: kg, description: "m + m0 (payload m0 = 0.1, unknown to the controller)"}
  inertia: {value: 1.1, nominal: 1.0, unit: kg m^2, description: I + I0}
  c:       {value: 1.0, unit: 1/s, description: "stream gradient, C(x) = c x (known)"}
kinetic_energy: mass/2 * (y_dot**2 + x_dot**2) + inertia/2 * theta_dot**2
potential_energy: 0
constraints:
  # no side slip relative to the water: the velocity across the heading is the stream's
  - cos(theta)*y_dot - sin(theta)*x_dot = c*x*cos(theta)
multipliers:
  - {name: lambda, unit: N}
inputs:
  - {name: tau_surge, unit: N}
  - {name: tau_yaw, unit: N m}
input_matrix:            # the paper's B (S^T B = diag(sin 2 theta, 1))
  - [cos(theta), 0]
  - [sin(theta), 0]
  - [0, 1]
z:
  names: [s, theta]      # s: distance travelled through the water
  units: [m, rad]
  S:
    - [sin(theta), 0]
    - [cos(theta), 0]
    - [0, 1]
eta: [c*x, 0, 0]         # the paper's eta (not the minimum-norm one)
