"""QoS profiles (docs/architecture.md §2): reliable for everything the lockstep barrier depends on,
sensor-data QoS for sensor streams in realtime mode where a lost frame is acceptable, and latched
(transient local, depth 1) for the launcher's handshakes: the start gate and the recorder's ready.
Also what the handshakes read from the graph: whether a writer has matched every reader it can
(:func:`reaches_every_reader`) and which nodes stand behind endpoints (:func:`known_nodes`)."""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
    qos_profile_sensor_data,
)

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


def reaches_every_reader(node, publisher, readers=None) -> bool:
    """``publisher``'s writer has matched at least one reader, and as many as ``node`` sees
    readers of its topic in the graph that its QoS can match.

    A reader's own match is not enough: DDS matches the two ends separately, and a volatile
    sample written while the reader has matched the writer but the writer not yet the reader
    is not delivered, reliable or not. In lockstep that sample is a tick nobody answers (a
    lockstep_timeout stall and a late tick; a node-per-process run in CI, 2026-12-24). A reader
    whose QoS can never match (``qos_check_compatible``: ERROR) is not waited for. ``readers``:
    the graph's readers of the topic when the caller has them already, else asked here."""
    qos = publisher.qos_profile
    if readers is None:
        readers = node.get_subscriptions_info_by_topic(publisher.topic_name)
    compatible = [r for r in readers if qos_check_compatible(qos, r.qos_profile)[0] != QoSCompatibility.ERROR]
    return publisher.get_subscription_count() >= max(1, len(compatible))


#: rmw_fastrtps's node name of an endpoint whose participant has not yet said which node owns it
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def known_endpoints(endpoints) -> list:
    """The graph endpoints (rclpy TopicEndpointInfo) whose node the graph knows: rmw_fastrtps names every
    endpoint ``_NODE_NAME_UNKNOWN_`` until the participant's node information arrives, so two unknown
    ones would look like one node (a robot host once took a harness's reader and writer for the world's
    so: test_robot_nodes, 1 run in 5)."""
    return [e for e in endpoints if e.node_name != UNKNOWN_NODE]


def known_nodes(endpoints) -> set[str]:
    """The fully qualified names of the nodes behind graph endpoints, those not known yet left out
    (:func:`known_endpoints`)."""
    return {f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in known_endpoints(endpoints)}
