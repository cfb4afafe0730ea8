# State of a mechanical system under affine constraints J(q)^T q' = A(q) (paper eq. 1, 2, 7).
# Published by the plant node or by whatever stands in its place (a vehicle bridge).
# Units are SI. For the boat on a river: q = [y m, x m, theta rad] (y downstream, x across),
# z = [distance travelled through the water m, heading rad], one constraint (lambda in N).

std_msgs/Header header            # stamp: the time this state refers to; frame_id: the model's world frame
string system                     # model name, e.g. "boat_on_river"
float64[] q                       # generalized coordinates, n
float64[] q_dot                   # generalized velocities, n
float64[] z                       # internal state of eq. (7), n - m
float64[] z_dot                   # z' with q' = S(q) z' + eta(q), n - m
float64[] multiplier              # Lagrange multiplier lambda of eq. (1), m (constraint force f = J lambda)
float64[] constraint_residual     # J(q)^T q' - A(q), m (zero to rounding in the simulator)
bool multiplier_is_estimate       # true when lambda is a model estimate rather than an exact plant value
