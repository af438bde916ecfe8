"""swarm_record's writer thread: messages go from the subscriptions' callbacks through a queue
into the :class:`~swarm_tracking.bag.writer.BagWriter`, so that compressing a chunk never blocks
the executor."""

from __future__ import annotations

import queue
import threading

from swarm_tracking.bag.writer import BagWriter


class BagSink(threading.Thread):
    """Writes queued messages ``(channel, log_time, data, publish_time, sequence)``, or lists of
    them (one per recorder wake: one queue hand-over, one thread switch, for a tick's worth of
    messages), into the bag, off the executor's thread; runs queued callables (registering a
    topic)."""

    STOP = object()

    def __init__(self, writer: BagWriter):
        super().__init__(name="bag-writer", daemon=True)
        self.writer = writer
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.error: BaseException | None = None

    def run(self) -> None:
        while True:
            item = self.queue.get()
            if item is self.STOP:
                return
            if self.error is not None:
                continue
            try:
                if type(item) is list:
                    self.writer.write_batch(item)
                elif callable(item):
                    item()
                else:
                    self.writer.write(*item)
            except BaseException as err:  # noqa: BLE001 - reported by the recorder, never a silent death
                self.error = err
