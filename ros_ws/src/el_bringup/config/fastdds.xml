<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the nodes a single-host run starts (FASTRTPS_DEFAULT_PROFILES_FILE).

     Loopback only: the builtin transports are replaced by shared memory plus a UDPv4 transport
     whose interface allowlist is 127.0.0.1, so every socket of a node is bound to loopback and
     nothing reaches the run from another host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone
     still binds UDP sockets to 0.0.0.0 and to the outside address: measured). The discovery
     range is left at SUBNET on purpose: with LOCALHOST the rmw adds its own sockets again.
     `el run` with its network option uses fastdds_network.xml instead (the same without the allowlist).

     The reliable writers' heartbeat is 50 ms instead of Fast DDS's 3 s: readers acknowledge on
     heartbeats, so with the default a node that waits for its last samples to be acknowledged
     before leaving (wait_for_all_acked) waited about 3 s at the end of every run. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>el_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>el_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="el_default_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>el_shm</transport_id>
          <transport_id>el_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>40</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
            <!-- A node that died is forgotten after 3 s instead of the default 20: until then its
                 writers are still there for the recorder (which closes once every writer is
                 gone) and its readers for the writers waiting for their last acknowledgements;
                 a realtime run that lost an agent waited about 20 s at its end. -->
            <leaseDuration>
              <sec>3</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="el_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
