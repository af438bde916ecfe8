"""Making a crashed bag whole, and describing a bag (``swarm_bag recover`` / ``swarm_bag info``).

:func:`recover` does what ``mcap recover`` does, for every file of a (split) bag: it streams each
file that its writer did not finish (no footer, a truncated last chunk) with the tolerant
:class:`~swarm_tracking.bag.reader.BagReader` and rewrites it into a complete MCAP (header,
chunks, message indexes, summary, footer) holding every message of its complete chunks, with
its schemas, channels (and their rosbag2 metadata) and metadata records unchanged. Files that
were finished are left byte for byte. Then metadata.yaml is written anew (version 9) from what the
files hold, when it was missing or stale (names other files, other counts), keeping its
``custom_data`` and adding ``custom_data.recovered``.

:func:`info` gathers what ``ros2 bag info`` prints (files, size, storage, duration, start and
end, messages, topics with type, count, serialization format) plus the chunk compression and
whether each file is finished; :func:`format_info` prints it.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
from collections import Counter
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from swarm_tracking.bag.reader import BagError, BagReader, FileState, bag_files, has_end_magic, read_metadata_yaml
from swarm_tracking.bag.writer import ROS_DISTRO, rosbag2_metadata, topic_metadata, write_metadata_yaml

RECOVER_LIBRARY = "swarm_tracking.bag recover"


def unfinished(path: str | Path) -> list[str]:
    """Why a bag needs :func:`recover` ([] when it does not): files without their end magic,
    no metadata.yaml, or a metadata.yaml that names other files. Cheap: reads no records."""
    path = Path(path)
    files = bag_files(path)
    reasons = [f"{f.name}: not finished (no footer)" for f in files if not has_end_magic(f)]
    if path.is_dir():
        info = read_metadata_yaml(path)
        if info is None:
            reasons.append("no readable metadata.yaml")
        elif [str(p) for p in info.get("relative_file_paths") or []] != [f.name for f in files]:
            reasons.append("metadata.yaml names other files")
    return reasons


def _rewrite(reader: BagReader, index: int, target: Path) -> tuple[FileState, Counter]:
    """Stream file ``index`` of ``reader`` into a complete MCAP at ``target``; returns the file's
    state and its messages per topic."""
    tmp = target.with_name(target.name + ".recovering")
    tmp.unlink(missing_ok=True)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[int, str] = {}
    counts: Counter = Counter()
    with open(tmp, "wb") as out:
        writer = None
        for record in reader.file_records(index):
            if writer is None:  # after the header record (profile, library) or the first record
                state = reader.states[index]
                compression = CompressionType.LZ4 if state.compression == {"lz4"} else CompressionType.ZSTD
                writer = Writer(out, chunk_size=1024 * 1024, compression=compression)
                writer.start(profile=state.profile or "ros2", library=state.library or RECOVER_LIBRARY)
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, bytes(record.data))
            elif isinstance(record, Channel):
                if record.id not in channel_ids:
                    channel_ids[record.id] = writer.register_channel(
                        record.topic,
                        record.message_encoding,
                        schema_ids.get(record.schema_id, 0),
                        dict(record.metadata),
                    )
                    topics[record.id] = record.topic
            elif isinstance(record, Message):
                if record.channel_id in channel_ids:
                    writer.add_message(
                        channel_ids[record.channel_id],
                        log_time=record.log_time,
                        data=bytes(record.data),
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    counts[topics[record.channel_id]] += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
        if writer is None:  # not even a header survived
            writer = Writer(out, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library=RECOVER_LIBRARY)
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    tmp.replace(target)
    return reader.states[index], counts


def _bag_topics(reader: BagReader, per_topic: Counter) -> list[tuple[dict, int]]:
    return [
        (
            topic_metadata(t.name, t.type, t.offered_qos_profiles, t.type_description_hash, t.serialization_format),
            per_topic.get(t.name, 0),
        )
        for t in reader.topics.values()
    ]


def recover(path: str | Path, output: str | Path | None = None) -> Path:
    """Make the bag at ``path`` complete (module docstring); ``output`` writes the recovered bag
    there (a new directory) instead of in place. Returns the bag directory."""
    path = Path(path)
    src_dir = path if path.is_dir() else path.parent
    out_dir = Path(output) if output is not None else src_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    reasons = unfinished(src_dir) if path.is_dir() else ["a bare .mcap file"]
    old = read_metadata_yaml(src_dir) or {}
    reader = BagReader(path)
    per_topic: Counter = Counter()
    files, rewritten = [], []
    for index, file in enumerate(reader.files):
        target = out_dir / file.name
        done = False
        if has_end_magic(file):  # finished, if it also reads through
            counts = Counter(
                reader.channels[(index, r.channel_id)].topic
                for r in reader.file_records(index)
                if isinstance(r, Message) and (index, r.channel_id) in reader.channels
            )
            state = reader.states[index]
            done = state.finalised and not state.truncated
            if done and target != file:
                shutil.copy2(file, target)
        if not done:
            state, counts = _rewrite(reader, index, target)
            rewritten.append({"file": file.name, "messages": state.messages, "error": state.error})
        per_topic.update(counts)
        files.append(
            {"path": file.name, "start_ns": state.start_ns, "end_ns": state.end_ns, "messages": state.messages}
        )
    if rewritten or reasons or output is not None:
        _write_metadata(out_dir, reader, files, per_topic, old, rewritten)
    return out_dir


def _write_metadata(out_dir: Path, reader: BagReader, files, per_topic, old: dict, rewritten: list) -> None:
    custom = dict(old.get("custom_data") or {})
    if rewritten:
        custom["recovered"] = json.dumps({"files": rewritten}, sort_keys=True)
    distro = old.get("ros_distro") or reader.metadata.get("rosbag2", {}).get("ros_distro") or ROS_DISTRO
    info = rosbag2_metadata(
        files,
        _bag_topics(reader, per_topic),
        {k: str(v) for k, v in custom.items()},
        distro,
        old.get("compression_format") or "",
        old.get("compression_mode") or "",
    )
    write_metadata_yaml(out_dir, info)


# ---------------------------------------------------------------------- info
def info(path: str | Path) -> dict:
    """What ``swarm_bag info`` prints, as a dict (crashed bags too: counts come from the records)."""
    path = Path(path)
    reader = BagReader(path)
    counts = reader.counts()
    meta = reader.bag_metadata or {}
    starts = [s.start_ns for s in reader.states if s.start_ns is not None]
    ends = [s.end_ns for s in reader.states if s.end_ns is not None]
    start, end = (min(starts), max(ends)) if starts else (None, None)
    compression = sorted(set().union(*(s.compression for s in reader.states)))
    return {
        "path": str(path),
        "files": [
            {
                "path": s.path.name,
                "bytes": s.path.stat().st_size,
                "messages": s.messages,
                "chunks": s.chunks,
                "compression": sorted(s.compression),
                "finished": s.finalised and not s.truncated,
                "error": s.error,
            }
            for s in reader.states
        ],
        "bytes": sum(s.path.stat().st_size for s in reader.states),
        "storage_identifier": "mcap",
        "metadata_version": meta.get("version"),
        "ros_distro": meta.get("ros_distro") or reader.metadata.get("rosbag2", {}).get("ros_distro", ""),
        "start_ns": start,
        "end_ns": end,
        "duration_ns": (end - start) if start is not None else 0,
        "messages": sum(counts.values()),
        "compression": compression,
        "compression_format": meta.get("compression_format", ""),
        "finished": reader.finalised and not reader.truncated,
        "unfinished": unfinished(path),
        "topics": [
            {
                "name": t.name,
                "type": t.type,
                "count": counts.get(t.name, 0),
                "serialization_format": t.serialization_format,
            }
            for t in sorted(reader.topics.values(), key=lambda t: t.name)
        ],
        "metadata": reader.metadata.get("swarm_tracking", {}),
    }


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def _when(ns: int | None) -> str:
    if ns is None:
        return "-"
    stamp = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.UTC)
    sec, nsec = divmod(ns, 1_000_000_000)
    return f"{stamp:%b %d %Y %H:%M:%S}.{nsec:09d} ({sec}.{nsec:09d})"


def format_info(data: dict) -> str:
    """``ros2 bag info``'s layout, plus compression and the state of each file."""
    label = "{:<19}".format
    lines = []
    for k, f in enumerate(data["files"]):
        state = "" if f["finished"] else "  (unfinished: run swarm_bag recover)"
        lines.append(label("Files:" if k == 0 else "") + f["path"] + state)
    topics = data["topics"]
    lines += [
        label("Bag size:") + _size(data["bytes"]),
        label("Storage id:") + data["storage_identifier"],
        label("ROS Distro:") + (data["ros_distro"] or "unknown"),
        label("Metadata version:")
        + (str(data["metadata_version"]) if data["metadata_version"] else "none (no metadata.yaml)"),
        label("Duration:") + f"{data['duration_ns'] / 1e9:.9f}s",
        label("Start:") + _when(data["start_ns"]),
        label("End:") + _when(data["end_ns"]),
        label("Messages:") + str(data["messages"]),
        label("Compression:")
        + (", ".join(data["compression"]) or "none")
        + " (chunks)"
        + (f", {data['compression_format']} (files)" if data["compression_format"] else ""),
        label("State:") + ("finished" if not data["unfinished"] else "unfinished: " + "; ".join(data["unfinished"])),
    ]
    width = max((len(t["name"]) for t in topics), default=0)
    twidth = max((len(t["type"]) for t in topics), default=0)
    cwidth = max((len(str(t["count"])) for t in topics), default=0)
    for k, t in enumerate(topics):
        lines.append(
            label("Topic information:" if k == 0 else "")
            + f"Topic: {t['name']:<{width}} | Type: {t['type']:<{twidth}} | Count: {t['count']:>{cwidth}} | "
            f"Serialization Format: {t['serialization_format']}"
        )
    if not topics:
        lines.append(label("Topic information:"))
    return "\n".join(lines)


def recover_if_unfinished(path: str | Path) -> str | None:
    """Recover the bag at ``path`` when :func:`unfinished` says it needs it (the launcher's end of
    run: a recorder that was killed or crashed leaves such a bag). Returns a one-line note of what
    was done, None when there was nothing to do (or no bag)."""
    try:
        reasons = unfinished(path)
    except BagError:
        return None
    if not reasons:
        return None
    out = recover(path)
    data = info(out)
    return f"recovered the unfinished bag in {out} ({'; '.join(reasons)}): {data['messages']} messages"
