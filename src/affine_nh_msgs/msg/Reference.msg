# Desired motion z_d(t) and its derivatives (paper section 2.3), and the desired multiplier lambda_d.
# Units follow z (boat: [m, rad]); derivatives are per second, per second squared, per second cubed.

std_msgs/Header header            # stamp: the time t at which z_d(t) is evaluated
float64[] z_d                     # n - m
float64[] z_d_dot                 # n - m
float64[] z_d_ddot                # n - m
float64[] z_d_dddot               # n - m
float64[] multiplier_d            # lambda_d, m (boat: N)
float64[] q_d                     # desired configuration from integrating eq. (7) along z_d, n (may be empty)
