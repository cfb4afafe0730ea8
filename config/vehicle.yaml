# The vessel behind the MAVLink vehicle bridge (and the vehicle emulator): calibrate on site,
# see docs/vehicle-bridge.md. Keys are the ROS parameters `vehicle.<key>` of vehicle_bridge.
# Defaults: a 1.1 kg model boat (the paper's m + m0); the paper scenario needs at most
# 3.4 N per thruster and 11 N/s (measured on the offline closed loop at 1 kHz, half_beam 0.3 m).
# The run configuration of the vessel: scripts/run_sim.sh --plant mavlink uses it unless --config is
# given. config/vessel.yaml is the paper's scenario with the robust options of the controller, chosen
# from scripts/study.sh robustness (why: in that file and in docs/vehicle-bridge.md).
run_config: vessel.yaml
vehicle:
  origin_north: 0.0            # m, river origin (y = x = 0) in the autopilot's local NED frame
  origin_east: 0.0             # m
  downstream_bearing_deg: 0.0  # deg clockwise from north of the downstream (+y) axis
  across: starboard            # +x points to the starboard (right) or port (left) side looking downstream
  half_beam: 0.3               # m, lateral offset of each thruster from the centre line
  thrust_curve: linear         # linear | quadratic  (normalized command -> thrust)
  max_forward_thrust: 10.0     # N per thruster
  max_reverse_thrust: 10.0     # N per thruster (magnitude)
  thrust_rate_limit: 200.0     # N/s per thruster
