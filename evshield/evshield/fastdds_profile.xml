<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of every process of an EV-Shield run (the launcher sets
     FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set).
     Timing only: rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST on top
     of it (no multicast, peers on 127.0.0.1), so the network stays loopback, and the
     ROS QoS of each endpoint (reliability, durability, history) on top of the writers'.
     Discovery: six node processes starting at once on 2 cores miss some of each other's
     initial announcements and find each other only at a later periodic one (seen 1.1-2.0 s
     after a publisher was created): announcing every 0.3 s instead cuts a run's start-up
     (spawn to graph connected) from 3.6 s to 2.6-2.9 s (bench/bench_startup.py).
     Writers: a reliable reader delivers in order, so a sample that did not reach it holds
     back every later one until the writer's next heartbeat has it sent again, by default
     3 s later; a short run is over by then, and its bag lost the rest of the stream (/clock
     cut short in 11 of 50 five-second runs with the single-threaded executor, 0 of 50 with a
     heartbeat every 0.1 s). -->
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
    <data_writer profile_name="evshield_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
