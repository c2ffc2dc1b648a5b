<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of a deployed run (`el run` with a deployment or a host count): UDPv4 only. The hosts are
     network namespaces of one machine and share /dev/shm, so the shared-memory transport would
     carry their traffic past the links the run impairs: it is off, and so are the builtin
     transports (which would bring it back). Each namespace has only lo and its own link, so
     UDP reaches nothing but the run's bridge. Discovery: multicast on the bridge, or a discovery
     server when the deployment asks for one (ROS_DISCOVERY_SERVER). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>el_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="el_default_participant" is_default_profile="true">
      <rtps>
        <userTransports>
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
            <!-- A node that died is forgotten after 5 s instead of the default 20 (its
                 subscribers, the recorder above all, wait that long for its writers to go);
                 ten announcements per lease, so even a link losing 20 % each way keeps it. -->
            <leaseDuration>
              <sec>5</sec>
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
          <nanosec>10000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
