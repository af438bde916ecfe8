"""QoS profiles (docs/architecture.md §2): reliable for everything the lockstep barrier depends on,
sensor-data QoS for sensor streams in realtime mode where a lost frame is acceptable, and latched
(transient local, depth 1) for the launcher's handshakes: the start gate and the recorder's ready."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

#: a late subscriber still gets the last message (ROS 1's latched topics)
LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)


def sensor_qos(mode: str) -> QoSProfile:
    """Lockstep needs every sensor message (one lost frame stalls a tick); realtime does not."""
    return RELIABLE if mode == "lockstep" else qos_profile_sensor_data
