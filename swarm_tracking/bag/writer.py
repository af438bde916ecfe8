"""A rosbag2-compatible bag writer (docs/architecture.md §5) over ``mcap.writer.Writer``.

Layout, as ``ros2 bag record -s mcap`` (Jazzy) writes it:

- a directory ``DIR`` with ``DIR/<name>_0.mcap`` and, written when the bag is closed,
  ``DIR/metadata.yaml`` (rosbag2 metadata **version 9**, jazzy's: topics with message counts, QoS
  profiles as a YAML list with string enums (``reliability: reliable``), type hashes, ``custom_data``,
  ``ros_distro``);
- MCAP profile ``ros2``; one ``ros2msg`` schema per type, named ``pkg/msg/Type``, holding the full
  message definition; channels with ``message_encoding`` ``cdr`` and the metadata
  ``offered_qos_profiles`` (the v9 profiles dumped to one YAML string, as rosbag2's mcap plugin
  does) and ``topic_type_hash``;
- zstd-compressed chunks, message indexes, statistics and summary; a ``rosbag2`` metadata
  record (``serialized_metadata``, ``ros_distro``) like rosbag2's own.

Crash safety (our choice; docs/algorithms.md is silent): every record goes to the kernel as soon as
mcap produces it (no user-space buffer), and a chunk is closed at least every ``flush_period``
wall seconds, so a SIGKILL loses at most the chunk in progress.
"""

from __future__ import annotations

import json
import os
import struct
import time
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from swarm_tracking.bag import _zstd  # noqa: F401
from swarm_tracking.bag.qos import (
    DEFAULT_QOS,  # noqa: F401  (re-exported)
    QOS_VERSION,
    normalise_profile,
    parse_profiles,
    profiles_yaml,
)
from swarm_tracking.bag.topics import message_definition, type_hash

METADATA_VERSION = QOS_VERSION  # 9, jazzy's: QoS enums as strings, metadata.yaml QoS as a YAML list
ROS_DISTRO = "jazzy"
LIBRARY = "swarm_tracking.bag"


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


def topic_metadata(
    name: str, typename: str, offered_qos_profiles, type_description_hash: str, serialization_format: str = "cdr"
) -> dict:
    """One ``topic_metadata`` entry of metadata.yaml v9 (QoS as a list of string-enum dicts)."""
    return {
        "name": name,
        "type": typename,
        "serialization_format": serialization_format,
        "offered_qos_profiles": [normalise_profile(p) for p in parse_profiles(offered_qos_profiles)],
        "type_description_hash": type_description_hash,
    }


def rosbag2_metadata(
    files: list[dict],
    topics: list[tuple[dict, int]],
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = ROS_DISTRO,
    compression_format: str = "",
    compression_mode: str = "",
) -> dict:
    """``rosbag2_bagfile_information`` version 9, as jazzy's rosbag2 writes it.

    ``files``: per file, in order, ``{"path", "start_ns", "end_ns", "messages"}`` (None times for
    an empty file); ``topics``: (topic_metadata, message count)."""
    starts = [f["start_ns"] for f in files if f.get("start_ns") is not None]
    ends = [f["end_ns"] for f in files if f.get("end_ns") is not None]
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(int(f["messages"]) for f in files),
        "topics_with_message_count": [{"topic_metadata": meta, "message_count": int(n)} for meta, n in topics],
        "compression_format": compression_format,
        "compression_mode": compression_mode,
        "relative_file_paths": [f["path"] for f in files],
        "files": [
            {
                "path": f["path"],
                "starting_time": {"nanoseconds_since_epoch": f.get("start_ns") or 0},
                "duration": {"nanoseconds": (f["end_ns"] - f["start_ns"]) if f.get("start_ns") is not None else 0},
                "message_count": int(f["messages"]),
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ros_distro,
    }


#: libyaml's dumper where PyYAML has it: the pure-Python one took about 3 s of CPU for the
#: metadata of a 7-robot bag (127 topics with their QoS profiles), twice
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump_yaml(data) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


def write_metadata_yaml(directory: Path, info: dict) -> None:
    """metadata.yaml, atomically (a reader never sees half of it)."""
    tmp = Path(directory) / "metadata.yaml.tmp"
    tmp.write_text(dump_yaml({"rosbag2_bagfile_information": info}))
    tmp.replace(Path(directory) / "metadata.yaml")


def rosbag2_record(info: dict, ros_distro: str = ROS_DISTRO) -> dict[str, str]:
    """The MCAP metadata record ``rosbag2`` that rosbag2's mcap plugin writes."""
    return {
        "serialized_metadata": dump_yaml(info),
        "ros_distro": ros_distro,
    }


def existing_bag_files(path: Path) -> list[str]:
    """The bag files (``*.mcap``, ``metadata.yaml``) already in directory ``path``. A run
    directory may hold other files (the launcher's scenario.yaml, launch.json, logs/): the bag
    goes beside them, but never over another bag."""
    path = Path(path)
    if not path.is_dir():
        return [path.name] if path.exists() else []
    return sorted(p.name for p in path.iterdir() if p.suffix == ".mcap" or p.name == "metadata.yaml")


class _PackedIndex(MessageIndex):
    """A chunk's MessageIndex record written in two writes (``MessageIndex.write``: two
    ``struct.pack`` and two writes a message): the same bytes."""

    def write(self, stream) -> None:
        records = self.records
        size = 16 * len(records)
        stream.write(_INDEX_HEADER.pack(_INDEX_OPCODE, 6 + size, self.channel_id, size))
        stream.write(struct.pack(f"<{2 * len(records)}Q", *[v for record in records for v in record]))


_INDEX_HEADER = struct.Struct("<BQHI")
_INDEX_OPCODE = int(Opcode.MESSAGE_INDEX)

#: a Message record's opcode, length, channel id, sequence, log and publish time (MCAP spec)
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE = int(Opcode.MESSAGE)


class _FastChunks:
    """The private state of an ``mcap.writer.Writer`` (mcap 1.6) that
    :meth:`BagWriter.write_batch` writes messages into, or None from :meth:`of` when the writer
    has not got it (no chunking, another mcap version)."""

    __slots__ = ("builder", "chunk_size", "finalize", "stats")

    @classmethod
    def of(cls, writer: Writer) -> _FastChunks | None:
        builder = getattr(writer, "_Writer__chunk_builder", None)
        stats = getattr(writer, "_Writer__statistics", None)
        chunk_size = getattr(writer, "_Writer__chunk_size", None)
        finalize = getattr(writer, "_Writer__finalize_chunk", None)
        record_writer = getattr(builder, "record_writer", None)
        if (
            builder is None
            or stats is None
            or not isinstance(chunk_size, int)
            or finalize is None
            or not hasattr(record_writer, "_buffer")
            or not isinstance(getattr(builder, "message_indices", None), dict)
        ):
            return None
        fast = cls()
        fast.builder, fast.stats, fast.chunk_size, fast.finalize = builder, stats, chunk_size, finalize
        return fast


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
        qos = profiles_yaml(offered_qos_profiles)
        channel_id = self._writer.register_channel(
            topic, "cdr", self._schemas[typename], {"offered_qos_profiles": qos, "topic_type_hash": digest}
        )
        self.topics[channel_id] = topic_metadata(topic, typename, qos, digest)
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
        self._flush_if_due()

    def write_batch(self, messages: Iterable[tuple]) -> None:
        """Write messages ``(channel_id, log_time, data, publish_time, sequence)`` in order: the
        same file, byte for byte, as :meth:`write` of each (test_bag_fast_writer), at a fraction
        of the Python per message (issue 9; ``bench/bench_recorder.py``).

        ``mcap.Writer.add_message`` builds a Message dataclass and writes a record in eight
        small writes, six ``struct.pack`` and two seeks; here a message is one ``struct.pack``
        of its 31-byte record header and two writes into the chunk in progress, with the
        writer's statistics and the chunk's message index kept as ``add_message`` keeps them.
        That reaches into ``mcap.Writer``'s private state (mcap 1.6): when it is not there (an
        unchunked writer, another mcap), every message goes through :meth:`write`. The
        ``flush_period`` is checked once a batch (a batch is one recorder wake's messages,
        written in well under a ms), not once a message."""
        fast = _FastChunks.of(self._writer)
        if fast is None:
            for message in messages:
                self.write(*message)
            return
        counts = self.counts
        start, end = self.start_ns, self.end_ns
        stats, builder = fast.stats, fast.builder
        channel_counts, indices = stats.channel_message_counts, builder.message_indices
        chunk_size, finalize = fast.chunk_size, fast.finalize
        pack = _MESSAGE_HEADER.pack
        opcode = _MESSAGE_OPCODE
        buffer = builder.record_writer._buffer
        offset = buffer.tell()
        for channel_id, log_time, data, publish_time, sequence in messages:
            log_time = int(log_time)
            publish_time = log_time if publish_time is None else int(publish_time)
            record = pack(opcode, 22 + len(data), channel_id, sequence, log_time, publish_time)
            # mcap.Writer.add_message's statistics
            if stats.message_count == 0:
                stats.message_start_time = log_time
            elif log_time < stats.message_start_time:
                stats.message_start_time = log_time
            if log_time > stats.message_end_time:
                stats.message_end_time = log_time
            channel_counts[channel_id] += 1
            stats.message_count += 1
            # ChunkBuilder.add_message's
            if builder.num_messages == 0:
                builder.message_start_time = log_time
            elif log_time < builder.message_start_time:
                builder.message_start_time = log_time
            if log_time > builder.message_end_time:
                builder.message_end_time = log_time
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _PackedIndex(channel_id=channel_id, records=[])
            index.records.append((log_time, offset))
            builder.num_messages += 1
            buffer.write(record)
            buffer.write(data)
            offset += 31 + len(data)
            # BagWriter.write's
            counts[channel_id] += 1
            if start is None or log_time < start:
                start = log_time
            if end is None or log_time > end:
                end = log_time
            if offset > chunk_size:  # Writer.__maybe_finalize_chunk
                finalize()
                buffer = builder.record_writer._buffer  # reset() gave the builder a new one
                offset = buffer.tell()
        self.start_ns, self.end_ns = start, end
        self._flush_if_due()

    def _flush_if_due(self) -> None:
        """:meth:`flush` once ``flush_period`` s have passed since the last one (None: never)."""
        if self.flush_period is not None and time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress: everything written so far survives a crash."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------------ the end
    def metadata(self) -> dict:
        """rosbag2_bagfile_information (version 9)."""
        total = sum(self.counts.values())
        file = {"path": self.file_name, "start_ns": self.start_ns, "end_ns": self.end_ns, "messages": total}
        topics = [(dict(meta), self.counts[cid]) for cid, meta in self.topics.items()]
        return rosbag2_metadata([file], topics, self.custom_data)

    def close(self) -> dict:
        """Finish the MCAP (summary, statistics, indexes) and write metadata.yaml; return the metadata."""
        if self.closed:
            return self.metadata()
        info = self.metadata()
        self._writer.add_metadata("rosbag2", rosbag2_record(info))
        self._writer.finish()
        self._file.close()
        write_metadata_yaml(self.path, info)
        self.closed = True
        return info

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
