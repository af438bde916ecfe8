"""zstd for the ``mcap`` library.

``mcap`` (1.6) compresses and decompresses zstd chunks through the ``zstandard`` package, which
is not among our dependencies, while ``backports.zstd`` (the standard library's ``compression.zstd``
from Python 3.14; a dependency of ``rosbags``) is. When ``zstandard`` is missing, this module gives
``mcap.writer`` and ``mcap.stream_reader`` a two-function stand-in built on it; the bytes are plain
zstd frames either way, so any MCAP reader opens the files. Readers that do not import
``swarm_tracking.bag`` need ``zstandard`` installed to read zstd chunks.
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


class ZstdShim:
    """The subset of the ``zstandard`` module API that ``mcap`` calls."""

    @staticmethod
    def compress(data: bytes, level: int = 3) -> bytes:
        return _zstd.compress(data, level)

    @staticmethod
    def decompress(data: bytes, max_output_size: int = 0) -> bytes:
        return _zstd.decompress(data)


def install() -> None:
    if getattr(mcap.writer, "zstandard", None) is None:
        mcap.writer.zstandard = ZstdShim
    if getattr(mcap.stream_reader, "zstandard", None) is None:
        mcap.stream_reader.zstandard = ZstdShim


install()
