"""Which topics and frames swarm_record keeps (docs/architecture.md §5): the topic selection and
the image thinning policy. Pure: no rclpy."""

from __future__ import annotations

import re
from dataclasses import dataclass

from swarm_tracking.bag.topics import normalise_topic

DEFAULT_IMAGES = "every:10"


@dataclass(frozen=True)
class ImagePolicy:
    """Which frames of an image topic to keep: ``all``, ``none`` or ``every:K``."""

    every: int  # 1 = all, 0 = none, K = one in K

    @classmethod
    def parse(cls, text: str) -> ImagePolicy:
        text = text.strip().lower()
        if text == "all":
            return cls(1)
        if text == "none":
            return cls(0)
        match = re.fullmatch(r"every:(\d+)", text)
        if match and int(match.group(1)) >= 1:
            return cls(int(match.group(1)))
        raise ValueError(f"--images must be all, none or every:K with K >= 1, got {text!r}")

    def keep(self, index: int) -> bool:
        """Keep the ``index``-th (0-based) frame of a topic?"""
        return self.every == 1 or (self.every > 1 and index % self.every == 0)

    def __str__(self) -> str:
        return {1: "all", 0: "none"}.get(self.every, f"every:{self.every}")


class TopicSelection:
    """Which topics to record: an explicit list, or everything; minus ``exclude`` (a regex
    searched in the name), hidden topics (a path component starting with ``_``) and our own
    ready topic."""

    def __init__(self, topics: list[str] | None, exclude: str | None, own: tuple[str, ...] = ()):
        self.explicit = [normalise_topic(t) for t in topics] if topics else None
        self.exclude = re.compile(exclude) if exclude else None
        self.own = set(own)

    def __call__(self, topic: str) -> bool:
        if topic in self.own or any(part.startswith("_") for part in topic.split("/")):
            return False
        if self.exclude is not None and self.exclude.search(topic):
            return False
        return self.explicit is None or topic in self.explicit
