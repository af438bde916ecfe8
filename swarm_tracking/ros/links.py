"""A node's connection report on ``/diagnostics``: what swarm_launch reads before it opens the
world's start gate (launcher.connection has the reading side and why both ends are needed).

Robot nodes (ros.robot_node), world_sim and swarm_record each publish one DiagnosticStatus
named ``<fully qualified node name>: connection`` until the run starts, with the message
"connected" once their own side is matched, and two KeyValues in JSON: ``inputs``, the topics
the node reads, and ``outputs``, per topic it writes, the reader nodes its writer has matched.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from swarm_tracking.interfaces import CONNECTION_SUFFIX
from swarm_tracking.ros.qos import known_nodes, reaches_every_reader


def matched_reader_nodes(node, publisher) -> list[str]:
    """The reader nodes (fully qualified names) ``publisher``'s writer has matched, as far as its
    process can tell: every reader node its graph shows once the writer has matched as many readers
    (ros.qos.reaches_every_reader), else none (which of them it has matched is not known)."""
    if not reaches_every_reader(node, publisher):
        return []
    return sorted(known_nodes(node.get_subscriptions_info_by_topic(publisher.topic_name)))


def connection_status(
    node_name: str,
    hardware_id: str,
    unmatched: list[str],
    inputs: Iterable[str],
    outputs: Mapping[str, Iterable[str]],
) -> DiagnosticStatus:
    """The report of node ``node_name`` (fully qualified): "connected" when ``unmatched`` (topics its
    own side has not matched) is empty, else what it waits for; ``inputs`` the topics it reads,
    ``outputs`` topic -> the reader nodes its writer has matched."""
    return DiagnosticStatus(
        name=f"{node_name}{CONNECTION_SUFFIX}",
        hardware_id=hardware_id,
        level=DiagnosticStatus.OK if not unmatched else DiagnosticStatus.WARN,
        message="connected" if not unmatched else "waiting for " + ", ".join(unmatched),
        values=[
            KeyValue(key="inputs", value=json.dumps(sorted(inputs))),
            KeyValue(key="outputs", value=json.dumps({topic: sorted(readers) for topic, readers in outputs.items()})),
        ],
    )
