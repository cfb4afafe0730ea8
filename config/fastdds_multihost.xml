<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS for runs across hosts (scripts/hosts.sh namespaces, or real machines): UDPv4 only.
  The default transports add shared memory, which Fast DDS uses between any two participants it
  takes to be on one host; network namespaces share /dev/shm, so without this file a "partitioned"
  pair of hosts keeps talking through shared memory. Point FASTRTPS_DEFAULT_PROFILES_FILE here
  (scripts/run_hosts.sh and the fault tests do) together with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET.
  The writer heartbeat is 0.1 s, as in fastdds_profiles.xml (a lost sample is repaired in time).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>affine_nh_udp</transport_id>
      <type>UDPv4</type>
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
