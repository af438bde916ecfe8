"""What the recorder left out of the bag (its metadata record)."""

from __future__ import annotations

from swarm_tracking.report.load import ROBOT_TOPIC, Run
from swarm_tracking.report.sections.common import number


def left_out_summary(run: Run) -> dict:
    """What the recorder left out of the bag (its metadata record ``swarm_tracking`` or
    metadata.yaml's ``custom_data``): the image policy, per-topic counts of received but not
    written messages, also grouped by the topic relative to /robot_i, and the topics it never
    subscribed. ``known`` is False when the bag carries no such record (a bag not written by
    swarm_record, or one whose recorder was killed before finalising)."""
    rec = run.recorder_metadata
    if not rec:
        return {"known": False, "text": "not recorded in the bag (no swarm_tracking metadata record)"}
    per_topic = rec.get("left_out") if isinstance(rec.get("left_out"), dict) else {}
    per_topic = {str(k): int(v) for k, v in per_topic.items() if number(v) is not None}
    grouped: dict[str, dict] = {}
    for topic, n in sorted(per_topic.items()):
        match = ROBOT_TOPIC.match(topic)
        key = f"/robot_*/{match.group(2)}" if match else topic
        g = grouped.setdefault(key, {"messages": 0, "topics": 0})
        g["messages"] += n
        g["topics"] += 1
    received = rec.get("received") if isinstance(rec.get("received"), dict) else {}
    total = number(rec.get("left_out_total"))
    total = int(total) if total is not None else sum(per_topic.values())
    skipped_topics = rec.get("skipped_topics") or []
    parts = [
        f"{n['messages']} of {key}" + (f" ({n['topics']} topics)" if n["topics"] > 1 else "")
        for key, n in grouped.items()
    ]
    text = (
        f"images {rec.get('images', '?')}: left out {total} messages"
        + (": " + ", ".join(parts) if parts else "")
        + (f"; topics not subscribed: {skipped_topics}" if skipped_topics else "")
    )
    return {
        "known": True,
        "images": rec.get("images"),
        "total": total,
        "per_topic": per_topic,
        "grouped": grouped,
        "received_total": int(sum(v for v in received.values() if number(v) is not None)) if received else None,
        "skipped_topics": skipped_topics,
        "text": text,
    }
