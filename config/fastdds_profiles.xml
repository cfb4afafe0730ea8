<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS defaults for the affine_nh nodes (scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless you set it yourself). ROS QoS (reliability, history, depth, durability) still comes
  from the nodes; this file only sets what ROS QoS cannot.

  heartbeatPeriod 0.1 s (Fast DDS default: 3 s). A reliable reader that misses a sample (a full
  shared-memory queue, e.g. a recorder under load) asks for it again only when the writer's next
  periodic heartbeat comes, and delivers nothing more of that topic until it has it. With 3 s a
  lock-step topic at 1.6 kHz runs through its 1000-sample history before the repair (lost
  samples), and a plant that waits at its end for its readers' acknowledgements
  (affine_nh_ros.executor.flush_publishers) waited 1.5 to 1.8 s; with 0.1 s, 0.18 to 0.26 s. Lock-step speed
  was the same (1.25 / 1.41 against 1.27 / 1.40 simulated s per wall s).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="affine_nh_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
