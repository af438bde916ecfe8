"""swarm_replay on bags that rosbag2 wrote (issue 12.8): rosbag2's own 5-file split test bag
replays every one of its 6074 messages, captured by a real swarm_record in another process;
a bag of types not installed here gives one warning line, not a traceback, and ``--strict``
makes it an exit-2 error. Real processes, real DDS."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import yaml
from bag_run import record_command, replay_command
from rosproc import start, stop

from swarm_tracking.bag.reader import BagReader

DATA = Path(__file__).parent / "data" / "rosbag2"
WBAG = DATA / "wbag"
CDR_TEST = DATA / "cdr_test"


def _metadata_counts(bag: Path) -> dict[str, int]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def test_a_five_file_rosbag2_split_bag_replays_all_its_messages(tmp_path, ros_env):
    expected = _metadata_counts(WBAG)
    topics = [f"/{t}" for t in expected]
    capture = start(
        [
            *record_command(),
            "--output",
            str(tmp_path / "capture"),
            "--topics",
            *topics,
            "--ready-topic",
            "",
            "--ready-timeout",
            "0",
            "--drain-quiet",
            "2",
        ],
        env=ros_env,
    )
    player = start(
        [*replay_command(), str(WBAG), "--rate", "0", "--wait-subscribers", "--start-timeout", "60", "--delay", "2"],
        env=ros_env,
    )
    try:
        out, err = player.communicate(timeout=120)
    finally:
        if player.poll() is None:
            stop(player)
        _, capture_err = stop(capture, timeout=30.0)
    assert player.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["messages"] == 6074 and result["topics"] == 8
    got = list(BagReader(tmp_path / "capture").messages())
    assert Counter(m.topic for m in got) == {f"/{t}": n for t, n in expected.items()}, capture_err[-2000:]
    # every recorded message (DDS may pad the CDR to 4 bytes on the wire: compare the decoded strings)
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    def text(data: bytes) -> str:
        return deserialize_message(data, String).data

    sent = sorted((f"/{m.topic}", text(m.data)) for m in BagReader(WBAG).messages())
    assert sorted((m.topic, text(m.data)) for m in got) == sent


def test_a_bag_of_uninstalled_types_gives_one_line_not_a_traceback(ros_env):
    proc = start([*replay_command(), str(CDR_TEST), "--rate", "0", "--delay", "0"], env=ros_env)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "test_msgs/msg/Arrays" in lines[0] and "test_msgs/msg/BasicTypes" in lines[0]
    assert "install" in lines[0] and "-test-msgs" in lines[0]  # the package to install (apt name)
    assert json.loads(out.strip().splitlines()[-1])["messages"] == 0

    strict = start([*replay_command(), str(CDR_TEST), "--strict"], env=ros_env)
    out, err = strict.communicate(timeout=60)
    assert strict.returncode == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "error" in err and "test_msgs" in err
