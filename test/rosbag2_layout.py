"""Write a bag exactly as jazzy's ``ros2 bag record -s mcap`` lays it out, with the ``mcap``
writer and none of our own bag code (so tests of our reader are not tests of our writer).

What rosbag2 (jazzy, rosbag2_storage_mcap/src/mcap_storage.cpp, rosbag2_storage/yaml.hpp,
qos.cpp) writes, and this copies:

- a directory ``NAME/`` with ``NAME_0.mcap``, ``NAME_1.mcap``, ... (``--max-bag-size`` splits) and
  ``metadata.yaml`` version 9;
- each file: MCAP profile ``ros2``, library ``libmcap <version>``; every topic's schema
  (``ros2msg``, the full definition with ``MSG:`` sections) and channel registered again in each
  file; channel ``message_encoding`` ``cdr`` and metadata ``offered_qos_profiles`` (the profiles
  as one YAML string, v9 string enums) and ``topic_type_hash`` (RIHS01); zstd chunks; a
  ``rosbag2`` metadata record (``serialized_metadata``) when a file is closed;
- metadata.yaml v9: ``offered_qos_profiles`` a YAML *list* of profiles with string enums
  (``history: keep_last``, ``reliability: reliable``), ``type_description_hash``, ``files`` and
  ``relative_file_paths`` in split order, ``custom_data``, ``ros_distro: jazzy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

import swarm_tracking.bag  # noqa: F401  (zstd for mcap where the zstandard package is missing)

INF = {"sec": 9223372036, "nsec": 854775807}


def jazzy_qos(reliability: str = "reliable", durability: str = "volatile", depth: int = 0) -> dict:
    return {
        "history": "keep_last",
        "depth": depth,
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INF),
        "lifespan": dict(INF),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INF),
        "avoid_ros_namespace_conventions": False,
    }


@dataclass
class Topic:
    name: str
    type: str
    msgdef: str
    type_hash: str
    qos: list[dict]


def write_rosbag2_bag(
    directory: Path, topics: list[Topic], messages: list[tuple[str, int, bytes]], files: int, chunk_size: int = 4096
) -> dict:
    """Write ``messages`` ((topic, log_time ns, cdr bytes), in time order) split evenly over
    ``files`` files; return the metadata.yaml content."""
    directory = Path(directory)
    directory.mkdir(parents=True)
    name = directory.name
    per_file = -(-len(messages) // files)
    file_infos, counts = [], dict.fromkeys((t.name for t in topics), 0)
    for k in range(files):
        part = messages[k * per_file : (k + 1) * per_file]
        path = f"{name}_{k}.mcap"
        with open(directory / path, "wb") as stream:
            writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library="libmcap 1.4.0")
            schemas, channels = {}, {}
            for t in topics:
                if t.type not in schemas:
                    schemas[t.type] = writer.register_schema(t.type, "ros2msg", t.msgdef.encode())
                channels[t.name] = writer.register_channel(
                    t.name,
                    "cdr",
                    schemas[t.type],
                    {
                        "offered_qos_profiles": yaml.safe_dump(t.qos, sort_keys=False).strip(),
                        "topic_type_hash": t.type_hash,
                    },
                )
            for topic, stamp, data in part:
                writer.add_message(channels[topic], log_time=stamp, data=data, publish_time=stamp)
                counts[topic] += 1
            info = {
                "path": path,
                "starting_time": {"nanoseconds_since_epoch": part[0][1] if part else 0},
                "duration": {"nanoseconds": part[-1][1] - part[0][1] if part else 0},
                "message_count": len(part),
            }
            file_infos.append(info)
            writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump({"files": [info]})})
            writer.finish()
    start = messages[0][1] if messages else 0
    meta = {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": messages[-1][1] - start if messages else 0},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": len(messages),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": t.qos,
                    "type_description_hash": t.type_hash,
                },
                "message_count": counts[t.name],
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in file_infos],
        "files": file_infos,
        "custom_data": {},
        "ros_distro": "jazzy",
    }
    (directory / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": meta}, sort_keys=False))
    return meta
