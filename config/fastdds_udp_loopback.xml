<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for one host: UDPv4 on 127.0.0.1 only, unicast discovery to localhost,
  no multicast, no shared-memory transport. What ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST gives, without
  the shared-memory transport that rmw_fastrtps adds in that mode (and whose port health check stalls
  every publish of a process for 333 ms when a node joins: docs/discovery_stalls.md).

  Use with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (LOCALHOST would replace these transports; SUBNET
  would add the multicast address to the initial peers):
      export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
      export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix coupled_ds_ros)/share/coupled_ds_ros/config/fastdds_udp_loopback.xml
  coupled_ds_ros.tools.dds_transport.udp_loopback_env() sets both and checks the result.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>coupled_ds_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <!-- participants per host found by the unicast discovery (rmw_fastrtps uses 32 for LOCALHOST) -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="coupled_ds_udp_loopback" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- a unicast metatraffic locator: Fast DDS then creates no default multicast locator -->
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
      <userTransports>
        <transport_id>coupled_ds_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
