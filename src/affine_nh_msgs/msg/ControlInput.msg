# Generalized control input tau of eq. (1), r components (boat: [surge force N, yaw moment N m]).

std_msgs/Header header                  # stamp: when tau was computed (controller clock)
float64[] tau                           # r
builtin_interfaces/Time state_stamp     # header.stamp of the ConstrainedState tau was computed from
uint64 sequence                         # control period counter since the controller's last reset
