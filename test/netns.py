"""Several "hosts" on one machine: Linux network namespaces joined by veth links to a bridge that
lives in a namespace of its own (the switch). Used by test_multihost.

Every interface and address is created inside these namespaces (a veth pair is made in the switch
namespace and one end moved into the host's namespace), so nothing is added to the machine's own
network namespace and no packet can reach a real interface: the only links out of a host
namespace end at the bridge, and the bridge has no other port. Needs root and ``ip`` (iproute2).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass

PREFIX = "swmh"  # every namespace this module creates is named swmh<pid>-<role>


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns add); CI runs as root"
    if shutil.which("ip") is None:
        return "needs the ip command (apt-get install iproute2) to create network namespaces"
    probe = f"{PREFIX}{os.getpid()}-probe"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if done.returncode != 0:
        return f"ip netns add failed (no CAP_SYS_ADMIN in this container?): {done.stderr.strip()}"
    try:
        for kind in ("bridge", "veth"):
            extra = ["peer", "name", "probe1"] if kind == "veth" else []
            add = ["ip", "-n", probe, "link", "add", "probe0", "type", kind, *extra]
            done = subprocess.run(add, capture_output=True)
            if done.returncode != 0:
                return f"cannot create a {kind} link in a network namespace: {done.stderr.decode().strip()}"
            subprocess.run(["ip", "-n", probe, "link", "del", "probe0"], capture_output=True)
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def ip(*args: str, netns: str | None = None) -> str:
    cmd = ["ip", *(["-n", netns] if netns else []), *args]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()}")
    return done.stdout


def remove_stale_namespaces() -> list[str]:
    """Delete namespaces left by an earlier run of this module whose process is gone (a run
    killed before its cleanup ran)."""
    removed = []
    for line in ip("netns", "list").splitlines():
        name = line.split()[0] if line.split() else ""
        if not name.startswith(PREFIX) or "-" not in name:
            continue
        pid = name[len(PREFIX) :].split("-", 1)[0]
        if pid.isdigit() and not os.path.exists(f"/proc/{pid}"):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
            removed.append(name)
    return removed


@dataclass(frozen=True)
class Host:
    role: str  # short name, e.g. "w"
    netns: str  # the namespace's name
    address: str  # its IPv4 address on the private network
    port: str  # its bridge port (in the switch namespace)
    interface: str = "eth0"  # its only interface besides lo

    def exec_prefix(self) -> list[str]:
        """Prefix of a command run on this host: ``ip netns exec`` execs the command in place,
        so the process keeps its pid (and process group) and stop() ends it as usual."""
        return ["ip", "netns", "exec", self.netns]


class PrivateNetwork:
    """A switch namespace with a bridge, and one namespace per role with an address
    ``subnet``.<1, 2, ...>/24 on a veth link to that bridge. With ``multicast=False`` the bridge
    forwards no multicast (no IGMP snooping, no multicast flooding to any port), like a network
    where multicast does not pass. A context manager: the namespaces (and with them every link
    and address) are gone on exit, also when the body raised."""

    def __init__(self, roles: list[str], subnet: str = "10.77.0", multicast: bool = True):
        self.multicast = multicast
        tag = f"{PREFIX}{os.getpid()}"
        self.switch = f"{tag}-sw"
        self.subnet = subnet
        self.hosts = {
            role: Host(role, f"{tag}-{role}", f"{subnet}.{i + 1}", f"port-{role}") for i, role in enumerate(roles)
        }

    def __enter__(self) -> PrivateNetwork:
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _create(self) -> None:
        sw = self.switch
        ip("netns", "add", sw)
        ip("link", "add", "br0", "type", "bridge", *([] if self.multicast else ["mcast_snooping", "0"]), netns=sw)
        ip("link", "set", "br0", "up", netns=sw)
        for h in self.hosts.values():
            ip("netns", "add", h.netns)
            ip("link", "set", "lo", "up", netns=h.netns)
            # both ends are born in the switch namespace; one moves into the host: the machine's own
            # namespace never holds any of them
            ip("link", "add", h.interface, "type", "veth", "peer", "name", h.port, netns=sw)
            ip("link", "set", h.interface, "netns", h.netns, netns=sw)
            ip("link", "set", h.port, "master", "br0", netns=sw)
            if not self.multicast:
                ip("link", "set", h.port, "type", "bridge_slave", "mcast_flood", "off", netns=sw)
            ip("link", "set", h.port, "up", netns=sw)
            ip("addr", "add", f"{h.address}/24", "dev", h.interface, netns=h.netns)
            ip("link", "set", h.interface, "up", netns=h.netns)
            # DDS discovery multicasts to 239.255.0.1: route multicast out of the private link
            ip("route", "add", "224.0.0.0/4", "dev", h.interface, netns=h.netns)

    def close(self) -> None:
        for ns in [*(h.netns for h in self.hosts.values()), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def namespaces(self) -> list[str]:
        return [self.switch, *(h.netns for h in self.hosts.values())]

    def port_bytes(self) -> dict[str, dict[str, int]]:
        """Bytes and packets each bridge port carried so far, per role (``rx`` = from the host
        into the switch, ``tx`` = from the switch to the host)."""
        links = json.loads(ip("-s", "-j", "link", "show", netns=self.switch))
        by_port = {link["ifname"]: link["stats64"] for link in links}
        out = {}
        for role, h in self.hosts.items():
            stats = by_port[h.port]
            out[role] = {
                "rx_bytes": stats["rx"]["bytes"],
                "tx_bytes": stats["tx"]["bytes"],
                "rx_packets": stats["rx"]["packets"],
                "tx_packets": stats["tx"]["packets"],
            }
        return out

    def interfaces(self, role: str) -> list[str]:
        return [link["ifname"] for link in json.loads(ip("-j", "link", "show", netns=self.hosts[role].netns))]


def fastdds_udp_only_profile(address: str) -> str:
    """A Fast DDS XML profile (FASTRTPS_DEFAULT_PROFILES_FILE) whose participants use only UDPv4 on
    the interface with ``address``: no shared-memory transport (processes in different network
    namespaces still share /dev/shm, and Fast DDS would carry their data through it, past the
    network) and no other interface."""
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>private_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>{address}</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="private_udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>private_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


FASTDDS_SHM = ("/dev/shm/fastrtps_", "/dev/shm/sem.fastrtps_", "/dev/shm/fast_datasharing")


def shm_mappings(pid: int) -> set[str]:
    """The Fast DDS shared-memory files (/dev/shm/fastrtps_*, sem.fastrtps_*, fast_datasharing*) process ``pid``
    has mapped; empty when it has none or is gone. (Other /dev/shm files, such as lttng's, are
    not Fast DDS transports.)"""
    try:
        with open(f"/proc/{pid}/maps") as f:
            paths = {line.split(None, 5)[5].strip() for line in f if len(line.split(None, 5)) == 6}
    except OSError:
        return set()
    return {p for p in paths if p.startswith(FASTDDS_SHM)}
