<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile the afm_ros launcher gives its nodes (FASTDDS_DEFAULT_PROFILES_FILE,
  unless the environment already names one). Only what ROS 2 QoS cannot express:

  - heartbeat_period: a reliable writer learns that its readers have a sample from the
    acknowledgement that follows a heartbeat. The plant waits, once at the end of a run,
    until the recorder acknowledged everything (a bag with every message); with Fast DDS's
    default of 3 s that wait took up to 3 s, with 0.5 s it takes at most about 0.5 s. A
    heartbeat goes to every reader of every writer that has unacknowledged samples, so
    shorter periods cost the run itself: 100 ms made the 440-tick benchmark's run 0.08 s
    slower on average over 5 paired runs (benchmarks/README.md). Lost samples are also
    repaired sooner.

  - leaseAnnouncement: the period of a participant's announcements to the participants it
    knows (default 3 s). When the nodes start together, a participant sometimes misses
    another's first announcements and matched it only at the next one: the workcell's
    start-up took ~5 s instead of ~2 s in 4 of 12 runs; with 0.5 s, in none of 36 (the
    slowest 2.9 s).

  Other RMW implementations ignore this file. Use it with `ros2 run` too:
    export FASTDDS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix afm_ros)/share/afm_ros/config/fastdds.xml
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="afm_ros_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="afm_ros_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>500000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
