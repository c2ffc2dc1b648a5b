<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS defaults for the nodes the launcher starts (FASTRTPS_DEFAULT_PROFILES_FILE).
     Only the reliable writers' heartbeat period changes, from Fast DDS's 3 s to 50 ms: readers
     acknowledge on heartbeats, so with the default a node that waits for its last samples to be
     acknowledged before leaving (wait_for_all_acked) waited about 3 s at the end of every run. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="el_default_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>40</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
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
