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
from swarm_tracking.ros.qos import known_endpoints, known_nodes, reaches_every_reader

#: wall s between a node's connection reports (robot nodes, world_sim, swarm_record)
CONNECTION_PERIOD = 0.25


class MatchedReaders:
    """The reader nodes (fully qualified names) a node's writers have matched, as far as its process
    can tell: for ``publisher``, every reader node its graph shows once the writer has matched as many
    readers (ros.qos.reaches_every_reader), else None (which of them it has matched is not known).

    A graph query builds Python objects per endpoint: asked afresh for its 4 topics per robot,
    world_sim's report cost 5.3 ms of CPU at 7 robots and 18.6 ms at 20, every 0.25 s. So a
    publisher's answer is kept while it is complete (every reader in the graph known by its node
    and matched) and neither its writer's match count nor the graph's reader count of its topic has
    changed, both counted without building endpoints: then the report costs 0.4-0.9 ms at 7 robots
    and 1.8 ms at 20. An incomplete answer is asked again: a node's name can arrive after its
    endpoint, with neither count changing."""

    def __init__(self, node):
        self.node = node
        self._answers: dict[int, tuple[tuple[int, int], list[str]]] = {}

    def __call__(self, publisher) -> list[str] | None:
        key = (publisher.get_subscription_count(), self.node.count_subscribers(publisher.topic_name))
        kept = self._answers.get(id(publisher))
        if kept is not None and kept[0] == key:
            return kept[1]
        readers = self.node.get_subscriptions_info_by_topic(publisher.topic_name)
        if not reaches_every_reader(self.node, publisher, readers):
            return None
        nodes = sorted(known_nodes(readers))
        if len(known_endpoints(readers)) == len(readers):  # complete: kept until a count changes
            self._answers[id(publisher)] = (key, nodes)
        return nodes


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
