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

  - nack_supression_duration (default 0): after sending a sample to a reliable reader in
    another process, the writer restarts that reader's NACK-suppression timer. At 0 the
    timer expires at once, so every such write wakes the participant's event thread:
    1.0-1.8 wakes per publish, 0.03-0.05 with 10 ms (benchmarks/publish_cost.py). With one
    reader in another process (composed mode: the recorder) a publish took 25.6 us
    (median of 3 runs, 11.4-28.7), 11.9 us with 10 ms (11.8-18.9). With three readers
    (separate processes) the readers' wake-ups dominate: 78.8 us with 10 ms, 77.0 us
    without, no gain. The cost of it: a NACK that arrives within 10 ms of a sample's
    sending is not answered; the reader asks again after the next heartbeat (above), so
    lost samples are still repaired. test_record_backpressure stops the recorder mid-run
    (its shared-memory ports overflow) and checks that the bag holds every message;
    test_multihost does the same over a link that drops 2 % of the packets, where tc
    netem is available.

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
        <nack_supression_duration>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </nack_supression_duration>
      </times>
    </data_writer>
  </profiles>
</dds>
