<?xml version="1.0" encoding="UTF-8" ?>
<!--
  swarm_tracking's Fast DDS transports (docs/dependency-costs.md, issue 9; README "DDS transport").
  Every executable of the package sets FASTRTPS_DEFAULT_PROFILES_FILE to this file unless the user
  set their own, and swarm_launch passes it to its children the same way.

  - shared memory with a 16 MiB segment: a tick of 12+ robots' 160x120 images plus the recorder
    overflows Fast DDS's default segment (~0.5 MiB), which then falls back to fragmented UDP with
    reliable retransmissions (measured: RTF 0.05 and 110 late robot-ticks at 12 robots, against
    RTF 0.21 and none with this profile);
  - UDPv4 only on 127.0.0.1: DDS never leaves this host, not even a bound socket;
  - Fast DDS's builtin transports off, so only these two exist.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>swarm_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>swarm_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="swarm_tracking_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>swarm_shm</transport_id>
        <transport_id>swarm_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
