<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of every process of an EV-Shield run (the launcher sets
     FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set).
     Only discovery timing: rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
     on top of it (no multicast, peers on 127.0.0.1), so the network stays loopback.
     Six node processes starting at once on 2 cores miss some of each other's initial
     announcements and find each other only at a later periodic one (seen 1.1-2.0 s after
     a publisher was created): announcing every 0.3 s instead cuts a run's start-up (spawn
     to graph connected) from 3.6 s to 2.6-2.9 s (bench/bench_startup.py). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="evshield_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>300000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
