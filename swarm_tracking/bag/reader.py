"""Reading bags written by :mod:`swarm_tracking.bag.writer` (or by rosbag2), finalised or not.

A finalised bag is read by any MCAP reader. A bag whose writer was killed has no summary and no
footer, which the seeking readers (``mcap.reader.make_reader``'s summary path, ``rosbags``) reject;
:class:`BagReader` reads every file by a non-seeking stream, so it returns every message up to
the last complete chunk, and :func:`recover` rewrites such a file so that all readers open it.

    python -m swarm_tracking.bag.reader info DIR
    python -m swarm_tracking.bag.reader recover DIR [--output NEWDIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel, Footer, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader

from swarm_tracking.bag import _zstd  # noqa: F401


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel_id: int


def mcap_file(path: str | Path) -> Path:
    """The .mcap file of a bag: the path itself, the file metadata.yaml names, or the directory's
    one .mcap file (a crashed bag has no metadata.yaml)."""
    path = Path(path)
    if path.is_file():
        return path
    meta = path / "metadata.yaml"
    if meta.exists():
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        return path / info["relative_file_paths"][0]
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{path}: no .mcap file")
    return files[0]


class BagReader:
    """Stream a bag's records once, tolerating a truncated end.

    Attributes after :meth:`scan` (or any full iteration): ``schemas``, ``channels`` (by id),
    ``metadata`` (MCAP metadata records by name), ``finalised`` (a footer was found), ``truncated``
    (the file ended inside a record: the writer did not finish).
    """

    def __init__(self, path: str | Path):
        self.file = mcap_file(path)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict] = {}
        self.statistics: Statistics | None = None
        self.finalised = False
        self.truncated = False

    def records(self) -> Iterator:
        self.finalised = self.truncated = False
        with open(self.file, "rb") as stream:
            reader = StreamReader(stream, validate_crcs=False)
            it = reader.records
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    return
                except Exception:  # noqa: BLE001 - EndOfFile, short read, bad length: the crash point
                    self.truncated = True
                    return
                if isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Statistics):
                    self.statistics = record
                elif isinstance(record, Footer):
                    self.finalised = True
                yield record

    def type_of(self, channel_id: int) -> str:
        channel = self.channels[channel_id]
        return self.schemas[channel.schema_id].name if channel.schema_id in self.schemas else ""

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The bag's messages in file order (the order they were received), optionally only
        those of ``topics``."""
        wanted = set(topics) if topics is not None else None
        for record in self.records():
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None or (wanted is not None and channel.topic not in wanted):
                    continue
                yield BagMessage(
                    channel.topic,
                    self.type_of(record.channel_id),
                    record.log_time,
                    record.publish_time,
                    record.sequence,
                    bytes(record.data),
                    record.channel_id,
                )

    def scan(self) -> BagReader:
        for _ in self.records():
            pass
        return self

    def counts(self) -> Counter:
        """Messages per topic (counted, so it works for a crashed file too)."""
        counts: Counter = Counter()
        for msg in self.messages():
            counts[msg.topic] += 1
        return counts

    def topic_types(self) -> dict[str, str]:
        return {c.topic: self.type_of(c.id) for c in self.channels.values()}


def read_messages(path: str | Path, topics: Iterable[str] | None = None) -> list[BagMessage]:
    """Every message (of ``topics``) of a bag in log-time order; ties keep the receiving order."""
    return sorted(BagReader(path).messages(topics), key=lambda m: m.log_time)


def recover(path: str | Path, output: str | Path | None = None) -> Path:
    """Rewrite a bag whose writer died into a finalised one that every reader opens: the
    messages up to the last complete chunk, their channels and schemas unchanged, a summary and
    a metadata.yaml. ``output`` None rewrites the bag in place; returns the bag directory."""
    from swarm_tracking.bag.writer import BagWriter

    src = mcap_file(path)
    bag_dir = Path(output) if output is not None else src.parent
    tmp_dir = src.parent / ".recovering"
    if tmp_dir.exists():
        shutil.rmtree(tmp_dir)
    reader = BagReader(src)
    writer = BagWriter(tmp_dir, flush_period=None, file_name=src.name if output is None else None)
    mapping: dict[int, int] = {}
    recovered = 0
    for record in reader.records():
        if isinstance(record, Message):
            channel = reader.channels.get(record.channel_id)
            if channel is None:
                continue
            if record.channel_id not in mapping:
                schema = reader.schemas.get(channel.schema_id)
                meta = dict(channel.metadata)
                mapping[record.channel_id] = writer.add_topic(
                    channel.topic,
                    schema.name,
                    meta.get("offered_qos_profiles", ""),
                    msgdef=schema.data.decode(),
                    type_description_hash=meta.get("topic_type_hash", ""),
                )
            writer.write(
                mapping[record.channel_id], record.log_time, bytes(record.data), record.publish_time, record.sequence
            )
            recovered += 1
    for name, data in reader.metadata.items():
        if name != "rosbag2":
            writer.add_metadata(name, data)
    previous = {}
    if (src.parent / "metadata.yaml").exists():
        previous = (
            yaml.safe_load((src.parent / "metadata.yaml").read_text())["rosbag2_bagfile_information"].get("custom_data")
            or {}
        )
    for key, value in previous.items():
        writer.set_custom_data(key, value)
    writer.set_custom_data(
        "recovered",
        {"from": src.name, "messages": recovered, "was_finalised": reader.finalised, "was_truncated": reader.truncated},
    )
    writer.close()
    bag_dir.mkdir(parents=True, exist_ok=True)
    new_file = tmp_dir / writer.file_name
    target = bag_dir / writer.file_name if output is not None else src
    new_file.replace(target)
    if output is None:
        (tmp_dir / "metadata.yaml").replace(bag_dir / "metadata.yaml")
    else:  # the metadata names the file by its new name already
        info = yaml.safe_load((tmp_dir / "metadata.yaml").read_text())
        (bag_dir / "metadata.yaml").write_text(yaml.safe_dump(info, default_flow_style=False, sort_keys=False))
    shutil.rmtree(tmp_dir)
    return bag_dir


def info(path: str | Path) -> dict:
    reader = BagReader(path)
    counts = reader.counts()
    types = reader.topic_types()
    return {
        "file": str(reader.file),
        "finalised": reader.finalised,
        "truncated": reader.truncated,
        "messages": sum(counts.values()),
        "topics": {t: {"type": types[t], "count": counts.get(t, 0)} for t in sorted(types)},
        "metadata": reader.metadata.get("swarm_tracking", {}),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m swarm_tracking.bag.reader",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="topics, types and message counts of a bag (crashed ones too)")
    p_info.add_argument("bag")
    p_rec = sub.add_parser("recover", help="make a crashed bag readable by every reader")
    p_rec.add_argument("bag")
    p_rec.add_argument("--output", help="write the recovered bag here instead of in place")
    options = parser.parse_args(argv)
    if options.command == "info":
        print(json.dumps(info(options.bag), indent=2))
    else:
        print(f"recovered bag: {recover(options.bag, options.output)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
