<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of `el run` with its network option: like fastdds.xml (shared memory, UDPv4, the 50 ms
     heartbeat) but UDP on every interface, so that nodes on other hosts discover the run. Only
     for a network you trust: anyone on it can then read and publish the run's topics. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>el_udp</transport_id>
        <type>UDPv4</type>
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
          <transport_id>el_udp</transport_id>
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
