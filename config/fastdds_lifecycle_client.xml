<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings of the short-lived lifecycle client (python -m affine_nh_ros.lifecycle, which
  scripts/lifecycle.sh and scripts/run_sim.sh run) in place of fastdds_profiles.xml: Fast DDS's own log
  output off. Every Fast DDS participant with the LOCALHOST discovery range takes a shared-memory port
  from one pool for the whole machine (fastrtps_port7000, 7001, ... in /dev/shm, whatever the domain).
  A port whose owner is alive but whose segment is gone (removed by another participant that found the
  owner too slow to answer its health check: a loaded or stopped process) makes every new participant
  print "[RTPS_TRANSPORT_SHM Error] Failed init_port fastrtps_portN: open_and_lock_file failed" in ANSI
  colours, on stdout, and take the next port: harmless, but on every lifecycle.sh call. The client says
  in its own words what failed (node not found, transition refused); the nodes keep Fast DDS's log.
  (A UDP-only client avoids the pool but needs multicast discovery: 1.9 to 13.7 s to find the node
  against 3.2 to 3.7 s, on the shared machine.) The writer profile of fastdds_profiles.xml is not
  needed here: the client's requests are retried every second by the client itself.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <log>
    <use_default>FALSE</use_default>
  </log>
</dds>
