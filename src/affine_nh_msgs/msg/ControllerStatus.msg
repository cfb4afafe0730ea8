# Every internal signal of the adaptive controller (paper eq. 11-13, 19, 20) and its health.

uint8 STATUS_OK = 0
uint8 STATUS_WAITING = 1                   # no state or no reference received yet
uint8 STATUS_STALE_STATE = 2               # last state older than the configured timeout: tau = 0
uint8 STATUS_STALE_REFERENCE = 3           # last reference older than the configured timeout: tau = 0
uint8 STATUS_INVALID_INPUT = 4             # last input rejected (NaN, inf, wrong length): last good state kept
uint8 STATUS_SINGULAR_INPUT_MATRIX = 5     # S(q)^T B(q) not invertible at this q: tau = 0

std_msgs/Header header
builtin_interfaces/Time state_stamp        # stamp of the state used in this period
uint64 sequence                            # same counter as ControlInput.sequence
float64[] e1                               # z_d - z, eq. (11)
float64[] e1_dot                           # z_d' - z'
float64[] e2                               # e1' + alpha1 e1, eq. (13)
float64[] mu                               # integral compensation term, eq. (19)
float64 theta_hat                          # adaptive estimate, eq. (20) (Remark 4 closed form)
float64[] multiplier_error                 # e_lambda = lambda - lambda_d, eq. (12)
float64[] multiplier_command               # lambda_c = lambda_d - k_lambda e_lambda (does not enter tau, see docs)
float64[] tau                              # the tau published in the same period
bool saturated                             # controller.tau_limit clipped tau in this period (anti-windup active)
bool adaptation_frozen                     # controller.adaptation_dead_zone held theta_hat in this period
float64 compute_time                       # s, wall time spent computing this period
float64 state_age                          # s, controller time minus state stamp
float64 reference_age                      # s, controller time minus reference stamp
uint8 status                               # one of STATUS_*
string detail                              # human-readable explanation of status
