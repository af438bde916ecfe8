"""Recording and replay of runs as rosbag2-compatible MCAP bags (docs/architecture.md §5).

- :mod:`.topics`: the topic table of docs/architecture.md §2 (names and types per robot count);
- :mod:`.qos`: rosbag2's ``offered_qos_profiles`` in both encodings (v8 integers, v9 strings);
- :mod:`.writer`: a rosbag2-layout bag writer over ``mcap.writer.Writer`` (metadata version 9);
- :mod:`.reader`: the one bag reader: streaming, split-aware, truncation-tolerant;
- :mod:`.recover`: ``recover`` (a crashed bag made whole) and ``info``; :mod:`.cli`: ``swarm_bag``;
- swarm_record: :mod:`.selection` (topics, image thinning), :mod:`.log_time`, :mod:`.sink` (the
  writer thread), :mod:`.recorder` (the node: raw CDR subscriptions, no decoding),
  :mod:`.record_cli` (the command line);
- :mod:`.player`: ``swarm_replay`` (raw CDR publishing under the bag's /clock).

Importing this package makes the ``mcap`` library able to (de)compress zstd chunks even where
the ``zstandard`` package is missing (see :mod:`._zstd`).
"""

from swarm_tracking.bag import _zstd  # noqa: F401  (installs the zstd codec into mcap)
