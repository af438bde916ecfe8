"""The one MCAP bag reader (docs/architecture.md §5): streaming, split-aware, truncation-tolerant.

A bag is a rosbag2 directory (``metadata.yaml`` and one or more ``.mcap`` files, as
:mod:`swarm_tracking.bag.writer` or ``ros2 bag record -s mcap`` write it, split bags included)
or a bare ``.mcap`` file. :func:`bag_files` lists its files in order: those metadata.yaml's
``relative_file_paths`` names (rosbag2's split order), then any other ``.mcap`` file of the
directory in natural order (a crashed writer leaves files that metadata.yaml does not name yet,
or no metadata.yaml at all).

:class:`BagReader` reads every file once, front to back, with ``mcap``'s non-seeking
``StreamReader``, chunk by chunk. A file whose writer was killed has no summary and no footer,
which the seeking readers (``mcap.reader.make_reader``'s summary path, ``rosbags``) reject; here
it simply ends: every message of every complete chunk is returned, the file is flagged
(``truncated``), and :func:`swarm_tracking.bag.recover.recover` rewrites it so that every reader
opens it. Used by swarm_replay, swarm_bag, swarm_report (``report.load``) and its servo figures.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from swarm_tracking.bag import _zstd  # noqa: F401

MAGIC = b"\x89MCAP0\r\n"


class BagError(FileNotFoundError):
    """No bag at the path (no such file or directory, or a directory without a .mcap file)."""


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel_id: int
    file_index: int = 0


@dataclass
class TopicInfo:
    """A topic of the bag, from its first channel (rosbag2's channel metadata)."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: str = ""
    type_description_hash: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""


@dataclass
class FileState:
    """What one pass found in one file of the bag."""

    path: Path
    profile: str = ""
    library: str = ""
    finalised: bool = False  # a footer was read
    truncated: bool = False  # the file ended inside a record (or a chunk did not decompress)
    error: str = ""
    chunks: int = 0
    compression: set[str] = field(default_factory=set)
    messages: int = 0
    start_ns: int | None = None
    end_ns: int | None = None


def _natural_key(name: str) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_metadata_yaml(path: str | Path) -> dict | None:
    """A bag directory's ``rosbag2_bagfile_information`` (None when missing or unreadable)."""
    path = Path(path)
    meta = path / "metadata.yaml" if path.is_dir() else path.parent / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        # libyaml's safe loader where PyYAML has it: the same documents, a tenth of the pure-Python
        # parser's time (the main job's metadata.yaml, read twice per BagReader: 0.25 s -> 0.04 s of CPU)
        info = (yaml.load(meta.read_text(), Loader=_SAFE_LOADER) or {}).get("rosbag2_bagfile_information")
    except (yaml.YAMLError, AttributeError, OSError):
        return None
    return info if isinstance(info, dict) else None


def bag_files(path: str | Path) -> list[Path]:
    """The ``.mcap`` files of a bag in reading order (module docstring)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"{path}: no such bag directory or .mcap file")
    listed: list[Path] = []
    info = read_metadata_yaml(path)
    for rel in (info or {}).get("relative_file_paths") or []:
        file = path / str(rel)
        if file.is_file() and file not in listed:
            listed.append(file)
    others = sorted((p for p in path.glob("*.mcap") if p not in listed), key=lambda p: _natural_key(p.name))
    files = listed + others
    if not files:
        raise BagError(f"{path}: no .mcap file in the directory")
    return files


def mcap_file(path: str | Path) -> Path:
    """The first .mcap file of a bag."""
    return bag_files(path)[0]


def has_end_magic(file: Path) -> bool:
    """The file ends with the MCAP magic, i.e. its writer finished it (a cheap check)."""
    try:
        with open(file, "rb") as f:
            f.seek(0, 2)
            if f.tell() < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), 2)
            return f.read() == MAGIC
    except OSError:
        return False


class BagReader:
    """Stream a bag's records once, file after file, tolerating a truncated end of any file.

    Attributes after :meth:`scan` (or any full iteration): ``files`` (paths), ``states``
    (:class:`FileState` per file), ``topics`` (:class:`TopicInfo` by name), ``channels`` and
    ``schemas`` (by (file index, id)), ``metadata`` (MCAP metadata records by name; a later file's
    wins), ``finalised`` (every file had its footer), ``truncated`` (some file ended inside a
    record).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.files = bag_files(self.path)
        self.file = self.files[0]
        self.bag_metadata = read_metadata_yaml(self.path)
        self.states: list[FileState] = [FileState(f) for f in self.files]
        self.schemas: dict[tuple[int, int], Schema] = {}
        self.channels: dict[tuple[int, int], Channel] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.metadata: dict[str, dict] = {}
        self.statistics: Statistics | None = None

    @property
    def finalised(self) -> bool:
        return all(s.finalised for s in self.states)

    @property
    def truncated(self) -> bool:
        return any(s.truncated for s in self.states)

    @property
    def truncated_files(self) -> list[Path]:
        return [s.path for s in self.states if s.truncated]

    # ------------------------------------------------------------------ records
    def file_records(self, index: int) -> Iterator:
        """Every record of file ``index`` (chunks broken up into their records), in file order."""
        state = self.states[index] = FileState(self.files[index])
        with open(state.path, "rb") as stream:
            it = StreamReader(stream, emit_chunks=True, validate_crcs=False).records
            while True:
                try:
                    record = next(it)
                    inner = [record]
                    if isinstance(record, Chunk):
                        inner = breakup_chunk(record)
                        state.chunks += 1
                        state.compression.add(record.compression or "none")
                except StopIteration:
                    return
                except Exception as err:  # noqa: BLE001 - EndOfFile, short read, bad length, bad chunk: the crash point
                    state.truncated = True
                    state.error = f"{type(err).__name__}: {err}"
                    return
                for rec in inner:
                    self._note(index, state, rec)
                    yield rec

    def _note(self, index: int, state: FileState, record) -> None:
        if isinstance(record, Message):
            state.messages += 1
            t = record.log_time
            state.start_ns = t if state.start_ns is None else min(state.start_ns, t)
            state.end_ns = t if state.end_ns is None else max(state.end_ns, t)
        elif isinstance(record, Schema):
            self.schemas[(index, record.id)] = record
        elif isinstance(record, Channel):
            self.channels[(index, record.id)] = record
            if record.topic not in self.topics:
                schema = self.schemas.get((index, record.schema_id))
                meta = dict(record.metadata)
                self.topics[record.topic] = TopicInfo(
                    name=record.topic,
                    type=schema.name if schema is not None else "",
                    serialization_format=record.message_encoding,
                    offered_qos_profiles=meta.get("offered_qos_profiles", ""),
                    type_description_hash=meta.get("topic_type_hash", ""),
                    schema_encoding=schema.encoding if schema is not None else "",
                    schema_data=bytes(schema.data) if schema is not None else b"",
                )
        elif isinstance(record, Header):
            state.profile, state.library = record.profile, record.library
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Statistics):
            self.statistics = record
        elif isinstance(record, Footer):
            state.finalised = True

    def records(self) -> Iterator[tuple[int, object]]:
        """(file index, record) for every record of every file, in order."""
        for index in range(len(self.files)):
            for record in self.file_records(index):
                yield index, record

    # ------------------------------------------------------------------ messages
    def type_of(self, channel_id: int, file_index: int = 0) -> str:
        channel = self.channels[(file_index, channel_id)]
        schema = self.schemas.get((file_index, channel.schema_id))
        return schema.name if schema is not None else ""

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The bag's messages in file order (the order they were written), optionally only
        those of ``topics``."""
        wanted = set(topics) if topics is not None else None
        for index, record in self.records():
            if not isinstance(record, Message):
                continue
            channel = self.channels.get((index, record.channel_id))
            if channel is None or (wanted is not None and channel.topic not in wanted):
                continue
            yield BagMessage(
                channel.topic,
                self.topics[channel.topic].type,
                record.log_time,
                record.publish_time,
                record.sequence,
                bytes(record.data),
                record.channel_id,
                index,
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
        return {name: t.type for name, t in self.topics.items()}


def read_messages(path: str | Path, topics: Iterable[str] | None = None) -> list[BagMessage]:
    """Every message (of ``topics``) of a bag in log-time order; ties keep the file order."""
    return sorted(BagReader(path).messages(topics), key=lambda m: m.log_time)
