"""zstd for the ``mcap`` library.

``mcap`` (1.6) compresses and decompresses zstd chunks through the ``zstandard`` package, which
is not among our dependencies, while ``backports.zstd`` (the standard library's ``compression.zstd``
from Python 3.14; a dependency of ``rosbags``) is. When ``zstandard`` is missing, this module gives
``mcap.writer`` and ``mcap.stream_reader`` a two-function stand-in built on it; the bytes are plain
zstd frames either way, so any MCAP reader opens the files. Readers that do not import
``swarm_tracking.bag`` need ``zstandard`` installed to read zstd chunks. Either way the writer
compresses at :data:`WRITE_LEVEL`.
"""

from __future__ import annotations

import mcap.stream_reader
import mcap.writer

try:  # pragma: no cover - depends on the environment
    import zstandard as _real  # noqa: F401

    HAVE_ZSTANDARD = True
except ImportError:
    HAVE_ZSTANDARD = False

try:
    from compression import zstd as _zstd  # Python >= 3.14
except ImportError:  # pragma: no cover
    from backports import zstd as _zstd


#: the zstd level of the chunks our bags are written with: 3, python-mcap's (it calls
#: ``zstandard.compress(chunk)`` at zstandard's default 3). Level 1 (mcap C++'s
#: ``CompressionLevel::Default``, which rosbag2's mcap plugin writes with) costs less: on the chunks
#: of a 30-robot run (bench_scale, 200 ticks, 87 MB) 0.56 ms of CPU per tick against 1.60, under 1 %
#: of that tick's CPU; but the bag is 12 % larger (ratio 2.89 -> 2.57), and the main job's 60 s,
#: 7-robot bag grew to 51.1 MB, past test_swarm_launch_e2e's 50 MB. Users keep bags, so 3 stays.
#: ``bench/bench_recorder.py --zstd-level`` compares them.
WRITE_LEVEL = 3


class ZstdShim:
    """The subset of the ``zstandard`` module API that ``mcap`` calls."""

    @staticmethod
    def compress(data: bytes, level: int = 3) -> bytes:
        return _zstd.compress(data, level)

    @staticmethod
    def decompress(data: bytes, max_output_size: int = 0) -> bytes:
        return _zstd.decompress(data)


class LevelledCompress:
    """``mcap.writer``'s ``zstandard``: ``compress(data)`` at :data:`WRITE_LEVEL` (``codec``: the
    ``zstandard`` module or :class:`ZstdShim`)."""

    def __init__(self, codec, level: int = WRITE_LEVEL):
        self.codec, self.level = codec, int(level)

    def compress(self, data: bytes) -> bytes:
        return self.codec.compress(data, self.level)


def install() -> None:
    codec = getattr(mcap.writer, "zstandard", None)
    if not isinstance(codec, LevelledCompress):
        mcap.writer.zstandard = LevelledCompress(ZstdShim if codec is None else codec)
    if getattr(mcap.stream_reader, "zstandard", None) is None:
        mcap.stream_reader.zstandard = ZstdShim


install()
