"""Recording and replay of runs as rosbag2-compatible MCAP bags (docs/architecture.md §5).

- :mod:`.topics`: the topic table of docs/architecture.md §2 (names and types per robot count);
- :mod:`.writer`: a rosbag2-layout bag writer over ``mcap.writer.Writer``;
- :mod:`.reader`: reading a bag (finalised or crashed) and ``recover``;
- :mod:`.recorder`: the ``swarm_record`` node (raw CDR subscriptions, no decoding);
- :mod:`.player`: ``swarm_replay`` (raw CDR publishing under the bag's /clock).

Importing this package makes the ``mcap`` library able to (de)compress zstd chunks even where
the ``zstandard`` package is missing (see :mod:`._zstd`).
"""

from swarm_tracking.bag import _zstd  # noqa: F401  (installs the zstd codec into mcap)
