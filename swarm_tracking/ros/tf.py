"""TF as REP-105 asks: each robot broadcasts ``robot_i/odom -> robot_i/base_link`` (nekf_estimator,
from its estimate) on its own relative ``tf``, and the static mounts ``base_link -> ir_link``
(ir_scanner) and ``base_link -> camera_optical_frame`` (camera) on its ``tf_static``; both
namespaced, so ``-r tf:=/tf -r tf_static:=/tf_static`` puts a robot on the global tree.

tf2_ros is not used (not on PyPI): the nodes publish tf2_msgs/TFMessage themselves with tf2's
QoS (tf: reliable, depth 100; tf_static: reliable, transient local, depth 1, one message with all
of a publisher's static transforms). tf2_msgs comes with a ROS install (rosdep key
``tf2_msgs``, apt ``ros-jazzy-tf2-msgs``); it has no PyPI wheel, so ``scripts/setup`` builds it
into the venv from ``third_party/tf2_msgs`` (upstream's message definitions, the same type hash).
A pip install without it has no TF: the node says so once in its log and everything else runs
unchanged.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # a pip install without scripts/setup's tf2_msgs build
    TFMessage = None

#: tf2_ros.TransformBroadcaster's QoS
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: tf2_ros.StaticTransformBroadcaster's QoS: late joiners get the mounts
TF_STATIC_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: a tf_static *listener's* QoS, as tf2_ros's StaticListenerQoS: depth 100, because a late joiner gets
#: every publisher's latched message at once (a robot has two: ir_scanner and camera), and a depth-1
#: reader keeps only the last of them (seen in CI: one of the two mounts missing after 90 s)
TF_STATIC_LISTENER_QOS = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

TF_AVAILABLE = TFMessage is not None


class TfBroadcaster:
    """Publishes geometry_msgs/TransformStamped lists on the node's relative ``tf`` (or
    ``tf_static``, where every call replaces the publisher's whole static set)."""

    def __init__(self, node, static: bool = False):
        self.static = static
        self.publisher = None
        if TFMessage is None:
            node.get_logger().info(
                "tf2_msgs is not installed (rosdep key tf2_msgs, apt ros-jazzy-tf2-msgs; scripts/setup builds it): "
                "no TF from this node"
            )
            return
        topic, qos = ("tf_static", TF_STATIC_QOS) if static else ("tf", TF_QOS)
        # a RobotNode's record output: its DDS write goes out with the rest of its executor's spin
        make = getattr(node, "create_record_output", node.create_publisher)
        self.publisher = make(TFMessage, topic, qos)

    def send(self, transforms: list) -> None:
        if self.publisher is not None:
            self.publisher.publish(TFMessage(transforms=list(transforms)))

    def send_serialised(self, data: bytes) -> None:
        """A TFMessage already serialised (ros.cdr.planar_tf): the per-tick odom -> base_link."""
        if self.publisher is not None:
            self.publisher.publish(data)
