<?xml version="1.0" encoding="UTF-8"?>
<!-- The Fast DDS participant of every pendubot node process on this host only
     (pendubot_common.spin.transport_scope): UDPv4 on the loopback, discovery by unicast to
     the loopback's well-known ports (as rmw_fastrtps does for
     ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), and no shared-memory transport. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>pendubot_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <!-- participants discoverable on this host: about the number of ROS processes -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="pendubot_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports><transport_id>pendubot_udp_loopback</transport_id></userTransports>
        <builtin>
          <discovery_config>
            <!-- a new participant announces itself for 2 s (Fast DDS: 5 in 0.5 s): the
                 graph's processes start at once and load for a second or two, and a peer
                 that missed the first announcements found it only at the next periodic
                 one, 3 s later -->
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <!-- a unicast locator: no multicast discovery locator is created -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
