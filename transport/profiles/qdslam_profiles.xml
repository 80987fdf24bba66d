<?xml version="1.0" encoding="UTF-8"?>
<!-- qdslam deployment profiles (Fast DDS 2.9 XML). Pass with --profile <this file> and pick a
     participant profile with --participant-profile (default "qdslam_or_network").

     * Processes on one host talk over shared memory (SHM transport, 64 MB segment: a 1M-point
       dense cloud is 32 MB).
     * Across hosts they use UDPv4, restricted to the interfaces in <interfaceWhiteList>: EDIT the
       address below to the OR network interface of this machine (one <address> per interface).
     * Discovery: multicast on the allowed interfaces plus the unicast <initialPeersList> (EDIT: the
       navigation workstation's address), which also works on networks that block multicast.
     * The domain id is not part of a profile: pass --domain (DdsOptions::domain_id). ROS 2 nodes
       must use the same ROS_DOMAIN_ID.

     "qdslam_single_host" keeps everything on this machine (SHM + UDP on 127.0.0.1 only). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>qdslam_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>qdslam_udp_or_network</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <!-- EDIT: this host's address on the OR network; keep 127.0.0.1 for local ROS 2 tools. -->
          <address>127.0.0.1</address>
          <address>192.168.10.20</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>qdslam_udp_local</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>16</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="qdslam_or_network">
      <rtps>
        <name>qdslam</name>
        <userTransports>
          <transport_id>qdslam_shm</transport_id>
          <transport_id>qdslam_udp_or_network</transport_id>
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
                <!-- EDIT: the navigation workstation (add one locator per peer host). -->
                <address>192.168.10.30</address>
              </udpv4>
            </locator>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>

    <participant profile_name="qdslam_single_host">
      <rtps>
        <name>qdslam</name>
        <userTransports>
          <transport_id>qdslam_shm</transport_id>
          <transport_id>qdslam_udp_local</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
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
