<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for every cube_sorter process (scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless it is set already). Only what ROS 2 QoS cannot say; ROS QoS (reliability, depth,
  durability) still comes from each node.

  Reliable writers announce what they sent every 100 ms instead of Fast DDS' default 3 s: a sample
  lost on the loopback (a 1.7-7 MB image arriving at the same socket) is asked for again and resent
  within about that, not 3 s later. Measured on the default scene: a photo's vision/markers reached
  the coordinator 3.4 s after its pick list (0.3-0.5 s for every other photo).

  Participants announce themselves every 250 ms instead of every 3 s: a node that starts after the
  others' first announcements (sort_cubes.sh starts five at once) is otherwise found only at their
  next one. Measured (five publishers, five subscribers started 2 s later): the first message
  0.8-2.3 s after the subscriber's node was made, 0.01-0.13 s with this; on the default scene the
  coordinator waited 2.5 s for robot_node's first status. Only the period is set: where the
  announcements go stays with rmw_fastrtps (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: no multicast,
  the peer 127.0.0.1).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="cube_sorter_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="cube_sorter_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>5000000</nanosec></nackResponseDelay>
      </times>
    </data_writer>
    <data_reader profile_name="cube_sorter_reader" is_default_profile="true">
      <times>
        <heartbeatResponseDelay><sec>0</sec><nanosec>5000000</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>
  </profiles>
</dds>
