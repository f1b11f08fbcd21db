<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the pamplate nodes when ROS_AUTOMATIC_DISCOVERY_RANGE is
  LOCALHOST (pamplate_runtime.dds selects it; docs/control.md, "A tool joining the graph").
  What rmw_fastrtps does for LOCALHOST (no multicast, 127.0.0.1 as the initial peer, UDP
  over loopback), without its shared-memory transport: opening a new participant's
  shared-memory port runs a health check that sleeps 333 ms while the participant's send
  lock is held, so every sample the node publishes waited for a tool that joined
  (measured: 0.33 s gaps in touchscreen and imu per `ros2 topic echo`).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>pamplate_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <!-- as rmw_fastrtps for LOCALHOST: initial peers on the ports of 32 participants -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <!-- pamplate_runtime.dds.RECEIVE_BUFFER: the 208 KiB default lost datagrams under load -->
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="pamplate_loopback" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- a unicast metatraffic locator: no multicast discovery -->
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports><transport_id>pamplate_loopback_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
