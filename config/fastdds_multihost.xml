<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS for runs across hosts (scripts/hosts.sh namespaces, or real machines): UDPv4 only.
  The default transports add shared memory, which Fast DDS uses between any two participants it
  takes to be on one host; network namespaces share /dev/shm, so without this file a "partitioned"
  pair of hosts keeps talking through shared memory. Point FASTRTPS_DEFAULT_PROFILES_FILE here
  (scripts/run_hosts.sh and the fault tests do) together with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET.
  The writer heartbeat is 0.1 s, as in fastdds_profiles.xml (a lost sample is repaired in time).
  Socket buffers 4 MiB (the kernel default is 208 KiB): a recorder on a third host taking the 1 kHz
  topics dropped datagrams from the full receive buffer faster than they were repaired. Measured
  with scripts/run_hosts.sh --mode realtime --duration 3 (2 runs each, load average 10): 6111 and
  12828 messages lost with the default buffers, 0 and 0 with these. Linux caps them at
  net.core.rmem_max / wmem_max (4 MiB here); raise those on a real machine if they are lower.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>affine_nh_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="affine_nh_multihost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>affine_nh_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="affine_nh_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
