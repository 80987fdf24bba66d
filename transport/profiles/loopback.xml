<?xml version="1.0" encoding="UTF-8"?>
<!-- qdslam loopback-only profile: nothing leaves the host (no multicast, no external interface).
     Used by tests and benchmarks (which additionally run inside a private network namespace).
     Load with: qdslam-echo --profile transport/profiles/loopback.xml  (participant profile
     "qdslam_loopback"), or FASTRTPS_DEFAULT_PROFILES_FILE for other Fast DDS programs. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>qdslam_loopback_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>qdslam_loopback_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>16</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="qdslam_loopback">
      <rtps>
        <name>qdslam-loopback</name>
        <userTransports>
          <transport_id>qdslam_loopback_shm</transport_id>
          <transport_id>qdslam_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <sendSocketBufferSize>4194304</sendSocketBufferSize>
        <listenSocketBufferSize>4194304</listenSocketBufferSize>
        <builtin>
          <discovery_config>
            <!-- A 3 s announcement burst: a participant that is slow to start on a loaded host
                 still discovers its peers at once instead of at the next 3 s announcement. -->
            <initialAnnouncements>
              <count>20</count>
              <period><nanosec>150000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
