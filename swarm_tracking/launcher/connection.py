"""Both ends of every link of the robots' chains matched, from the nodes' own reports (pure data).

DDS matches a writer and a reader separately in each of their processes, and a volatile sample
written while the reader has matched the writer but the writer not yet the reader is lost,
reliable or not. Each robot node says on ``/diagnostics`` whether its own ends are matched
(ros.links: "connected"), which covers its readers; a writer cannot tell that a reader its
graph has not shown yet exists. So the launcher puts the reports side by side: every input a
node reports must appear, by the node's name, among the readers its writer has matched. In a
node-per-process run the chain's first tick was lost so (a lockstep_timeout stall and a late
tick in CI, 2026-12-24), with every node "connected"; and a recorder that had matched world_sim
lost the first 10 ticks of ``/world/robots`` (test_faults_launch, 1 clean-clone CI run of 2,
2026-12-24), which is why world_sim and the recorder report too.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class NodeLinks:
    """One node's report: its inputs (topics) and, per chain output, the readers it has matched."""

    inputs: tuple[str, ...] = ()
    outputs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @classmethod
    def from_values(cls, values: Iterable) -> NodeLinks:
        """From a DiagnosticStatus's KeyValues ``inputs`` and ``outputs`` (JSON); missing or
        unreadable ones read as none (a node of another version still says connected or not)."""
        fields = {kv.key: kv.value for kv in values}
        try:
            inputs = tuple(json.loads(fields.get("inputs", "[]")))
            outputs = {topic: tuple(readers) for topic, readers in json.loads(fields.get("outputs", "{}")).items()}
        except (ValueError, AttributeError, TypeError):
            return cls()
        return cls(inputs, outputs)


def unmatched_link(reports: Mapping[str, NodeLinks]) -> str | None:
    """The first link whose writer has not shown its reader yet, as text, or None when all have.

    Parameters
    ----------
    reports : node name (fully qualified) -> its NodeLinks: the robots' nodes, world_sim and the
        recorder (ros.links). A topic several nodes write (``/diagnostics``) must show the reader in
        every one of their reports.

    Inputs no reporting node writes (a tool's topic, the launcher's own) are left out.
    """
    writers: dict[str, list[tuple[str, set[str]]]] = {}
    for name, links in reports.items():
        for topic, readers in links.outputs.items():
            writers.setdefault(topic, []).append((name, set(readers)))
    wanted = sorted((name, topic) for name, links in reports.items() for topic in links.inputs)
    for reader, topic in wanted:
        for writer, readers in sorted(writers.get(topic, []), key=lambda w: w[0]):
            if reader not in readers and writer != reader:
                return f"{writer} has not matched {reader}'s reader of {topic}"
    return None
