<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The loopback Fast DDS profile of tvsl_control's nodes. With TVSL_DDS_PROFILE=loopback (the
  tests, the demo, the soak, the benchmarks) tvsl_control/nodes/dds.py points
  FASTRTPS_DEFAULT_PROFILES_FILE here before rclpy.init; the users' default (system) leaves
  Fast DDS to its defaults or their own profile.

  * Transports: shared memory, and UDPv4 on the loopback interface only. The builtin transports
    would also receive on every other interface (sockets bound to 0.0.0.0). Discovery still
    follows ROS_AUTOMATIC_DISCOVERY_RANGE: with LOCALHOST, rmw_fastrtps clears the multicast
    locators and adds 127.0.0.1 as the initial peer on top of this profile.
  * Shared memory: a deeper port queue (4096 messages instead of 512) and a 2 MB segment, so a
    recorder whose listener thread is starved for a while (2 cores, 3 processes) does not have
    messages discarded at its port.
  * Participant announcements every 0.25 s instead of 3 s: a participant that joins late is
    found within about that time (a probe measured ~2.7 s before).
  * Writers: no heartbeat piggy-backed on every sample once the history is full (each one made
    every reliable reader answer with an ACKNACK, a wake-up of the writer's process per sample);
    a periodic heartbeat every 50 ms instead of 3 s keeps loss repair and wait_for_all_acked
    prompt. NACK suppression 10 ms instead of 0: the writer restarts that timer for every sample
    and reliable reader, and with 0 each restart woke its event thread (a context switch per
    sample and reader); a pending 10 ms timer absorbs the restarts. A NACK for a sample younger
    than 10 ms is answered at the next heartbeat instead.
  The QoS of every publisher and subscription (reliability, history depth) stays what the
  nodes ask for; rmw_fastrtps publishes synchronously by default.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>tvsl_shm</transport_id>
            <type>SHM</type>
            <segment_size>2097152</segment_size>
            <port_queue_capacity>4096</port_queue_capacity>
        </transport_descriptor>
        <transport_descriptor>
            <transport_id>tvsl_udp_loopback</transport_id>
            <type>UDPv4</type>
            <interfaceWhiteList>
                <address>127.0.0.1</address>
            </interfaceWhiteList>
        </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tvsl_control" is_default_profile="true">
        <rtps>
            <userTransports>
                <transport_id>tvsl_shm</transport_id>
                <transport_id>tvsl_udp_loopback</transport_id>
            </userTransports>
            <useBuiltinTransports>false</useBuiltinTransports>
            <builtin>
                <discovery_config>
                    <leaseDuration>
                        <sec>10</sec>
                    </leaseDuration>
                    <leaseAnnouncement>
                        <sec>0</sec>
                        <nanosec>250000000</nanosec>
                    </leaseAnnouncement>
                </discovery_config>
            </builtin>
        </rtps>
    </participant>
    <data_writer profile_name="tvsl_control_writer" is_default_profile="true">
        <qos>
            <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
        </qos>
        <times>
            <heartbeatPeriod>
                <sec>0</sec>
                <nanosec>50000000</nanosec>
            </heartbeatPeriod>
            <nackSupressionDuration>
                <sec>0</sec>
                <nanosec>10000000</nanosec>
            </nackSupressionDuration>
        </times>
    </data_writer>
</profiles>
