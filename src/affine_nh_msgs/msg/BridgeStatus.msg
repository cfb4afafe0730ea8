# Health of a bridge that stands in the plant's place (e.g. the MAVLink vehicle bridge).

std_msgs/Header header
bool link_up                        # heartbeats and telemetry arriving within the timeout
float64 telemetry_age               # s since the last telemetry message
bool armed                          # vehicle reports armed
float64[] thrust_requested          # N, per thruster, before saturation and rate limiting
float64[] thrust_commanded          # N, per thruster, as sent
bool saturated                      # a thruster limit or rate limit was active this period
uint64 saturation_count             # periods with saturation since start
uint64 rejected_messages            # telemetry or commands rejected as malformed or non-finite
string detail
