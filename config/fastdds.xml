<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the gatgs_ros fleet on real networks (scripts/netns_fleet.sh uses it;
     on robots: export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/gatgs_ros/config/fastdds.xml).
     Fast DDS's reliable writers announce their samples (heartbeat) every 3 s by default,
     so a lost sense, action or feature reply is sent again seconds later: with 10% of
     the datagrams dropped, 0.1 steps/s and robots lost.  Every 10 ms, and prompt
     acknowledgements, bring it to 16-22 steps/s with every robot kept (every 50 ms:
     3-5 steps/s; every 5 ms: no steadier gain; docs/results.md). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="gatgs_writer" is_default_profile="true">
    <times>
      <initialHeartbeatDelay><sec>0</sec><nanosec>5000000</nanosec></initialHeartbeatDelay>
      <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>1000000</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="gatgs_reader" is_default_profile="true">
    <times>
      <initialAcknackDelay><sec>0</sec><nanosec>1000000</nanosec></initialAcknackDelay>
      <heartbeatResponseDelay><sec>0</sec><nanosec>1000000</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
