# The vessel behind the MAVLink vehicle bridge (and the vehicle emulator): calibrate on site,
# see docs/vehicle-bridge.md. Keys are the ROS parameters `vehicle.<key>` of vehicle_bridge.
# Defaults: a 1.1 kg model boat (the paper's m + m0); the paper scenario needs at most
# 3.4 N per thruster and 11 N/s (measured on the offline closed loop at 1 kHz, half_beam 0.3 m).
# The run configuration of the vessel: scripts/run_sim.sh --plant mavlink uses it unless --config is
# given. config/vessel.yaml is the paper's scenario with the robust options of the controller, chosen
# from scripts/study.sh robustness (why: in that file and in docs/vehicle-bridge.md).
run_config: vessel.yaml
vehicle:   # meaning, unit and range of each key: docs/interfaces.md (from affine_nh_core/parameters.yaml)
  origin_north: 0.0            # m
  origin_east: 0.0             # m
  downstream_bearing_deg: 0.0  # deg clockwise from north
  across: starboard            # starboard | port
  half_beam: 0.3               # m
  thrust_curve: linear         # linear | quadratic
  max_forward_thrust: 10.0     # N per thruster
  max_reverse_thrust: 10.0     # N per thruster (magnitude)
  thrust_rate_limit: 200.0     # N/s per thruster
