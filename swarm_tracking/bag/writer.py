"""A rosbag2-compatible bag writer (docs/architecture.md §5) over ``mcap.writer.Writer``.

Layout, as ``ros2 bag record -s mcap`` (Jazzy) writes it:

- a directory ``DIR`` with ``DIR/<name>_0.mcap`` and, written when the bag is closed,
  ``DIR/metadata.yaml`` (rosbag2 metadata version 8: topics with message counts, QoS, type hashes,
  ``custom_data``, ``ros_distro``);
- MCAP profile ``ros2``; one ``ros2msg`` schema per type, named ``pkg/msg/Type``, holding the full
  message definition; channels with ``message_encoding`` ``cdr`` and the metadata
  ``offered_qos_profiles`` (YAML, as in metadata.yaml) and ``topic_type_hash``;
- zstd-compressed chunks, message indexes, statistics and summary; a ``rosbag2`` metadata
  record (``serialized_metadata``, ``ros_distro``) like rosbag2's own.

Crash safety (our choice; docs/algorithms.md is silent): every record goes to the kernel as soon as
mcap produces it (no user-space buffer), and a chunk is closed at least every ``flush_period``
wall seconds, so a SIGKILL loses at most the chunk in progress.
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from swarm_tracking.bag import _zstd  # noqa: F401
from swarm_tracking.bag.topics import message_definition, type_hash

METADATA_VERSION = 8
ROS_DISTRO = "jazzy"
LIBRARY = "swarm_tracking.bag"

#: rosbag2 v8 default when a publisher's QoS is unknown: reliable, volatile, keep last 10
DEFAULT_QOS = {
    "history": 1,
    "depth": 10,
    "reliability": 1,
    "durability": 2,
    "deadline": {"sec": 9223372036, "nsec": 854775807},
    "lifespan": {"sec": 9223372036, "nsec": 854775807},
    "liveliness": 1,
    "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
    "avoid_ros_namespace_conventions": False,
}


class _KernelFile:
    """A write-only file with no user-space buffer: every write is an os.write, so what mcap
    wrote survives a SIGKILL of the process."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        self.pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def qos_yaml(profiles: Iterable[Mapping[str, Any]] | str | None) -> str:
    """rosbag2 v8 ``offered_qos_profiles``: a YAML list of QoS dicts as one string."""
    if isinstance(profiles, str):
        return profiles
    profiles = list(profiles or [])
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip()


def qos_dict(profile) -> dict:
    """An rclpy QoSProfile as a rosbag2 v8 QoS dict (rmw enum numbers)."""

    def duration(d) -> dict:
        ns = d.nanoseconds if hasattr(d, "nanoseconds") else int(d)
        if ns <= 0 or ns >= 9223372036854775807:
            ns = 9223372036854775807  # infinite, as rosbag2 writes it
        sec, nsec = divmod(ns, 1_000_000_000)
        return {"sec": int(sec), "nsec": int(nsec)}

    return {
        "history": int(profile.history.value),
        "depth": int(profile.depth),
        "reliability": int(profile.reliability.value),
        "durability": int(profile.durability.value),
        "deadline": duration(profile.deadline),
        "lifespan": duration(profile.lifespan),
        "liveliness": int(profile.liveliness.value),
        "liveliness_lease_duration": duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def existing_bag_files(path: Path) -> list[str]:
    """The bag files (``*.mcap``, ``metadata.yaml``) already in directory ``path``. A run
    directory may hold other files (the launcher's scenario.yaml, launch.json, logs/): the bag
    goes beside them, but never over another bag."""
    path = Path(path)
    if not path.is_dir():
        return [path.name] if path.exists() else []
    return sorted(p.name for p in path.iterdir() if p.suffix == ".mcap" or p.name == "metadata.yaml")


class BagWriter:
    """Write a rosbag2 MCAP bag directory.

    >>> bag = BagWriter("run1")
    >>> cid = bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist", [DEFAULT_QOS])
    >>> bag.write(cid, log_time_ns, cdr_bytes)
    >>> bag.close()
    """

    def __init__(
        self,
        path: str | Path,
        chunk_size: int = 1024 * 1024,
        compression: str = "zstd",
        flush_period: float | None = 1.0,
        overwrite: bool = False,
        file_name: str | None = None,
    ):
        self.path = Path(path)
        if self.path.exists() and not overwrite and (held := existing_bag_files(self.path)):
            raise FileExistsError(f"{self.path} already holds a bag ({', '.join(held)})")
        self.path.mkdir(parents=True, exist_ok=True)
        self.file_name = file_name or f"{self.path.name}_0.mcap"
        self.mcap_path = self.path / self.file_name
        if overwrite:
            for old in (self.mcap_path, self.path / "metadata.yaml"):
                old.unlink(missing_ok=True)
        self._file = _KernelFile(self.mcap_path)
        kinds = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
            "": CompressionType.NONE,
        }
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        self._writer.start(profile="ros2", library=LIBRARY)
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self.topics: dict[int, dict] = {}
        self.counts: dict[int, int] = defaultdict(int)
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.custom_data: dict[str, str] = {}
        self.closed = False

    # ------------------------------------------------------------------ structure
    def add_topic(
        self,
        topic: str,
        typename: str,
        offered_qos_profiles: Iterable[Mapping] | str | None = None,
        msgdef: str | None = None,
        type_description_hash: str | None = None,
    ) -> int:
        """Register a topic (a schema for its type once, one channel); return its channel id."""
        if typename not in self._schemas:
            text = msgdef if msgdef is not None else message_definition(typename)
            self._schemas[typename] = self._writer.register_schema(typename, "ros2msg", text.encode())
        digest = type_description_hash if type_description_hash is not None else type_hash(typename)
        qos = qos_yaml(offered_qos_profiles)
        channel_id = self._writer.register_channel(
            topic, "cdr", self._schemas[typename], {"offered_qos_profiles": qos, "topic_type_hash": digest}
        )
        self.topics[channel_id] = {
            "name": topic,
            "type": typename,
            "serialization_format": "cdr",
            "offered_qos_profiles": qos,
            "type_description_hash": digest,
        }
        return channel_id

    def set_custom_data(self, key: str, value: Any) -> None:
        """A key of metadata.yaml's custom_data (rosbag2 wants strings: others are JSON-encoded)."""
        self.custom_data[key] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """An MCAP metadata record (string values; others are JSON-encoded)."""
        self._writer.add_metadata(
            name, {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in data.items()}
        )

    # ------------------------------------------------------------------ messages
    def write(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None, sequence: int = 0
    ) -> None:
        self._writer.add_message(
            channel_id,
            log_time=int(log_time),
            data=data,
            publish_time=int(log_time if publish_time is None else publish_time),
            sequence=sequence,
        )
        self.counts[channel_id] += 1
        self.start_ns = log_time if self.start_ns is None else min(self.start_ns, log_time)
        self.end_ns = log_time if self.end_ns is None else max(self.end_ns, log_time)
        if self.flush_period is not None and time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress: everything written so far survives a crash."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------------ the end
    def metadata(self) -> dict:
        """rosbag2_bagfile_information (version 8)."""
        start = self.start_ns or 0
        duration = (self.end_ns - start) if self.end_ns is not None else 0
        total = sum(self.counts.values())
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": dict(meta), "message_count": self.counts[cid]} for cid, meta in self.topics.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": dict(self.custom_data),
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> dict:
        """Finish the MCAP (summary, statistics, indexes) and write metadata.yaml; return the metadata."""
        if self.closed:
            return self.metadata()
        info = self.metadata()
        self._writer.add_metadata(
            "rosbag2",
            {
                "serialized_metadata": yaml.safe_dump(info, default_flow_style=False, sort_keys=False),
                "ros_distro": ROS_DISTRO,
            },
        )
        self._writer.finish()
        self._file.close()
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")
        self.closed = True
        return info

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
