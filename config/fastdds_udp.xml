<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for the robot PC: UDPv4 only, no shared-memory transport.

  Why (docs/discovery_stalls.md): with Fast DDS's shared-memory transport, a participant that discovers a
  new local participant opens that participant's shared-memory port while holding its send-resources
  mutex; the port's health check can sleep healthy_check_timeout_ms / 3 (333 ms) in that lock, and every
  publish() of the process waits for it. The control loop's commands and joint states stop for 333 ms
  whenever someone starts a ROS process on the same PC (`ros2 topic echo`, RViz, a bag).

  Use with the default discovery range (SUBNET, or SYSTEM_DEFAULT), on every process of the loop:
      export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix coupled_ds_ros)/share/coupled_ds_ros/config/fastdds_udp.xml
  Not with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: in Jazzy, rmw_fastrtps then replaces the profile's
  transports with its own shared-memory + UDPv4 pair (rmw_fastrtps_shared_cpp/src/participant.cpp, 8.4.1);
  for one host use fastdds_udp_loopback.xml instead.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>coupled_ds_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="coupled_ds_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>coupled_ds_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
