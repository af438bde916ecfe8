"""The bag tools (docs/architecture.md §5): writer and reader units, then real recorded runs (world_sim +
robots + swarm_record as real processes): the bag opens with the mcap reader and with rosbags,
has every topic of docs/architecture.md §2 with its type, its counts match what the nodes published, SIGINT
finalises it, SIGKILL leaves it readable up to the last complete chunk, and recover() makes it
open everywhere."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import pytest
import yaml
from bag_run import clean_fastdds_shm, record_command, record_run
from diagnostic_msgs.msg import DiagnosticArray
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message

import swarm_tracking.bag  # noqa: F401  (zstd for mcap)
from swarm_tracking.bag.log_time import header_stamped, log_time_ns, stamp_ns, stamp_rule
from swarm_tracking.bag.reader import BagReader, read_messages
from swarm_tracking.bag.recover import recover
from swarm_tracking.bag.selection import ImagePolicy, TopicSelection
from swarm_tracking.bag.topics import (
    ROBOT_TOPICS,
    WORLD_TOPICS,
    cdr_stamp_ns,
    expected_topics,
    message_definition,
    stamped,
)
from swarm_tracking.bag.writer import DEFAULT_QOS, BagWriter


def _twist(x: float):
    from geometry_msgs.msg import Twist

    t = Twist()
    t.linear.x, t.angular.z = x, -x
    return t


def _point(sec: int, nanosec: int = 0, x: float = 0.0):
    from geometry_msgs.msg import PointStamped

    p = PointStamped()
    p.header.stamp.sec, p.header.stamp.nanosec, p.header.frame_id = sec, nanosec, "robot_0/base_link"
    p.point.x = x
    return p


def _anyreader_messages(bag: Path) -> list:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return [(conn.topic, ts, reader.deserialize(raw, conn.msgtype)) for conn, ts, raw in reader.messages()]


def _mcap_reader_counts(path: Path) -> dict[str, int]:
    """Counts through mcap's seeking reader (summary, chunk indexes), by topic."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts: dict[str, int] = {}
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        stats = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert {t: n for t, n in stats.items() if n} == counts
    return counts


# ---------------------------------------------------------------------- units
def test_writer_makes_a_rosbag2_mcap_bag(tmp_path):
    bag = tmp_path / "unit"
    with BagWriter(bag) as writer:
        cmd = writer.add_topic("/robot_0/cmd_vel", "geometry_msgs/msg/Twist", [DEFAULT_QOS])
        goal = writer.add_topic("/robot_0/interaction/goal", "geometry_msgs/msg/PointStamped", [DEFAULT_QOS])
        for k in range(50):
            writer.write(cmd, k * 50_000_000, serialize_message(_twist(k * 0.1)))
            writer.write(goal, k * 50_000_000, serialize_message(_point(0, k * 50_000_000, x=float(k))))
        writer.set_custom_data("swarm_tracking", {"images": "all"})
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "unit_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (
        info["version"] == 9 and info["storage_identifier"] == "mcap" and info["relative_file_paths"] == ["unit_0.mcap"]
    )
    assert info["message_count"] == 100 and info["duration"]["nanoseconds"] == 49 * 50_000_000
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/robot_0/cmd_vel"]["message_count"] == 50
    assert topics["/robot_0/cmd_vel"]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    # v9 (jazzy): metadata.yaml's QoS is a YAML list with string enums; the channel's is that list as one string
    assert topics["/robot_0/cmd_vel"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert yaml.safe_load(info["custom_data"]["swarm_tracking"]) == {"images": "all"}
    with open(bag / "unit_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 100 and summary.statistics.chunk_count >= 1
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "geometry_msgs/msg/Twist": "ros2msg",
            "geometry_msgs/msg/PointStamped": "ros2msg",
        }
        point_schema = next(s for s in summary.schemas.values() if s.name.endswith("PointStamped")).data.decode()
        assert "MSG: std_msgs/Header" in point_schema and "MSG: builtin_interfaces/Time" in point_schema
        assert all(
            c.message_encoding == "cdr"
            and yaml.safe_load(c.metadata["offered_qos_profiles"])[0]["durability"] == "volatile"
            for c in summary.channels.values()
        )
        assert all(chunk.compression == "zstd" for chunk in summary.chunk_indexes)
        assert "rosbag2" in {m.name for m in reader.iter_metadata()}
        twists = [
            deserialize_message(m.data, type(_twist(0)))
            for _, c, m in reader.iter_messages(topics=["/robot_0/cmd_vel"])
        ]
    assert [t.linear.x for t in twists] == [k * 0.1 for k in range(50)]
    decoded = _anyreader_messages(bag)
    assert len(decoded) == 100
    goals = [(ts, m.point.x) for topic, ts, m in decoded if topic.endswith("goal")]
    assert goals == [(k * 50_000_000, float(k)) for k in range(50)]


def _mixed_messages() -> tuple[list, list]:
    """Messages ``(channel, log time, CDR, publish time, sequence)`` for :func:`_write_mixed_bag`:
    small and image-sized ones, log times out of order; the second list has a fourth channel,
    added mid-run. Serialised once (rclpy leaves CDR padding bytes unset, so two serialisations
    of one message may differ)."""
    from sensor_msgs.msg import Image

    image = Image()
    image.height, image.width, image.encoding, image.step = 120, 160, "rgb8", 480
    messages = []
    for k in range(120):
        t = k * 50_000_000 + (7_000_000 if k % 5 == 0 else 0) - (3_000_000 if k % 7 == 0 else 0)
        image.header.stamp.sec, image.header.stamp.nanosec = divmod(t, 1_000_000_000)
        image.data = bytes([k % 251]) * (57_600 if k % 3 == 0 else 9_000)
        messages.append((1, t, serialize_message(_twist(k * 0.1)), t + 1, k))
        messages.append((2, t + 2, serialize_message(_point(0, t % 1_000_000_000, x=float(k))), None, 0))
        messages.append((3, t, serialize_message(image), t, k // 2))
    late = [(4, 6_000_000_000 + k, serialize_message(_twist(-k)), None, k) for k in range(30)]
    return messages, late


def _write_mixed_bag(bag: Path, how: str, messages: tuple[list, list]) -> None:
    """:func:`_mixed_messages` through BagWriter.write one by one (``plain``) or write_batch
    (``batch``), in chunks of 64 kB so that several close inside a batch."""
    first, late = messages
    with BagWriter(bag, chunk_size=64 * 1024, flush_period=None) as writer:
        assert writer.add_topic("/robot_0/cmd_vel", "geometry_msgs/msg/Twist", [DEFAULT_QOS]) == 1
        assert writer.add_topic("/robot_0/interaction/goal", "geometry_msgs/msg/PointStamped", [DEFAULT_QOS]) == 2
        assert writer.add_topic("/robot_0/camera/image_raw", "sensor_msgs/msg/Image", [DEFAULT_QOS]) == 3
        if how == "plain":
            for m in first[:150]:
                writer.write(*m)
        else:
            for i in range(0, 150, 40):
                writer.write_batch(first[i : min(i + 40, 150)])
        assert writer.add_topic("/robot_1/cmd_vel", "geometry_msgs/msg/Twist", [DEFAULT_QOS]) == 4  # mid-chunk
        second = first[150:] + late
        if how == "plain":
            for m in second:
                writer.write(*m)
        else:
            writer.write_batch(second)
            writer.write_batch([])


def test_batch_writes_give_the_same_bag_byte_for_byte(tmp_path, monkeypatch):
    """BagWriter.write_batch (the recorder's writer thread, issue 9) against write, message by
    message: the same .mcap bytes and metadata.yaml, and the bag reads back the same with mcap's
    seeking reader and with rosbags."""
    import swarm_tracking.bag.writer as writer_module

    bags, messages = {}, _mixed_messages()
    for how in ("plain", "batch", "fallback"):
        bags[how] = tmp_path / how / "mixed"
        with monkeypatch.context() as patch:
            if how == "fallback":
                patch.setattr(writer_module._FastChunks, "of", classmethod(lambda cls, w: None))
            _write_mixed_bag(bags[how], "plain" if how == "plain" else "batch", messages)
    files = {how: (bag / "mixed_0.mcap").read_bytes() for how, bag in bags.items()}
    meta = {how: (bag / "metadata.yaml").read_text() for how, bag in bags.items()}
    assert files["batch"] == files["plain"] and files["fallback"] == files["plain"]
    assert meta["batch"] == meta["plain"] and meta["fallback"] == meta["plain"]
    with open(bags["batch"] / "mixed_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary.statistics.chunk_count > 10 and summary.statistics.message_count == 390
    assert _mcap_reader_counts(bags["batch"] / "mixed_0.mcap") == {
        "/robot_0/cmd_vel": 120,
        "/robot_0/interaction/goal": 120,
        "/robot_0/camera/image_raw": 120,
        "/robot_1/cmd_vel": 30,
    }
    plain, batch = _anyreader_messages(bags["plain"]), _anyreader_messages(bags["batch"])
    assert len(batch) == 390
    assert [(t, ts) for t, ts, _ in batch] == [(t, ts) for t, ts, _ in plain]
    goals = [m.point.x for t, _, m in batch if t.endswith("goal")]
    assert goals == [float(k) for k in range(120)]


def test_message_definitions_cover_every_table_type():
    for typ in {**WORLD_TOPICS, **ROBOT_TOPICS}.values():
        text = message_definition(typ)
        assert text and "MSG: " + typ.replace("/msg/", "/") not in text  # the type itself comes first, unnamed
    assert (
        stamped("sensor_msgs/msg/Image")
        and stamped("rosgraph_msgs/msg/Clock")
        and not stamped("geometry_msgs/msg/Twist")
    )
    table = expected_topics(3)
    assert len(table) == len(WORLD_TOPICS) + 3 * len(ROBOT_TOPICS)
    assert (
        table["/robot_2/cmd_vel"].type == "geometry_msgs/msg/TwistStamped"
        and not table["/robot_2/servo/status"].required
    )


def test_stamps_are_read_from_raw_cdr_and_bad_ones_fall_back_to_the_clock():
    from rosgraph_msgs.msg import Clock

    data = serialize_message(_point(12, 345))
    assert cdr_stamp_ns(data) == 12_000_000_345
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 3, 50_000_000
    assert cdr_stamp_ns(serialize_message(clock)) == 3_050_000_000
    big_endian = bytes([0, 0, 0, 0]) + (7).to_bytes(4, "big") + (9).to_bytes(4, "big")
    assert cdr_stamp_ns(big_endian) == 7_000_000_009
    assert cdr_stamp_ns(data[:10]) is None  # truncated
    assert header_stamped("geometry_msgs/msg/PointStamped") and not header_stamped("geometry_msgs/msg/Twist")
    clock_ns = 12_000_000_000
    assert log_time_ns(data, True, clock_ns) == 12_000_000_345  # the header stamp
    assert log_time_ns(data[:10], True, clock_ns) == clock_ns  # truncated: receipt time
    assert log_time_ns(serialize_message(_point(1_700_000_000)), True, clock_ns) == clock_ns  # a wall-clock stamp
    assert log_time_ns(serialize_message(_twist(1.0)), False, clock_ns) == clock_ns


def test_image_policy_and_topic_selection():
    assert [ImagePolicy.parse("every:3").keep(i) for i in range(7)] == [True, False, False, True, False, False, True]
    assert all(ImagePolicy.parse("all").keep(i) for i in range(5)) and not any(
        ImagePolicy.parse("none").keep(i) for i in range(5)
    )
    for bad in ("every:0", "some", "every:-2"):
        with pytest.raises(ValueError):
            ImagePolicy.parse(bad)
    sel = TopicSelection(None, r"image_raw$", own=("/recorder/ready",))
    assert (
        sel("/robot_0/cmd_vel")
        and not sel("/robot_0/camera/image_raw")
        and not sel("/recorder/ready")
        and not sel("/_hidden/x")
    )
    only = TopicSelection(["robot_0/cmd_vel", "/clock"], None)
    assert only("/robot_0/cmd_vel") and only("/clock") and not only("/robot_1/cmd_vel")


def test_every_table_type_has_a_stamp_rule_and_arrays_use_their_first_element():
    """Log times come from the messages' own stamps (bag/log_time.py): every type of the topic
    table has one once cmd_vel is TwistStamped; MarkerArray (and TFMessage) carry theirs in their
    first element; a type with none is logged at the sim time of receipt."""
    from visualization_msgs.msg import Marker, MarkerArray

    rules = {typ: stamp_rule(typ) for typ in {**WORLD_TOPICS, **ROBOT_TOPICS}.values()}
    assert rules["visualization_msgs/msg/MarkerArray"] == "first_element" and rules["rosgraph_msgs/msg/Clock"] == "time"
    assert stamp_rule("geometry_msgs/msg/TwistStamped") == "header" and stamp_rule("tf2_msgs/msg/TFMessage") == (
        "first_element"
    )
    assert {t for t, r in rules.items() if r == "none"} <= {"geometry_msgs/msg/Twist"}  # cmd_vel before TwistStamped
    markers = MarkerArray()
    for k in range(2):
        m = Marker()
        m.header.stamp.sec, m.header.stamp.nanosec = 4, 100 + k
        markers.markers.append(m)
    data = serialize_message(markers)
    assert stamp_ns(data, "first_element") == 4_000_000_100
    assert log_time_ns(data, "first_element", 5_000_000_000) == 4_000_000_100
    assert stamp_ns(serialize_message(MarkerArray()), "first_element") is None  # empty: no stamp
    assert log_time_ns(serialize_message(MarkerArray()), "first_element", 7) == 7
    assert log_time_ns(serialize_message(_twist(1.0)), "none", 9) == 9


CRASHING_WRITER = textwrap.dedent("""
    import os, sys, time
    import swarm_tracking.bag
    from rclpy.serialization import serialize_message
    from geometry_msgs.msg import Twist
    from swarm_tracking.bag.writer import BagWriter, DEFAULT_QOS
    w = BagWriter(sys.argv[1], flush_period=None, chunk_size=4096)
    cid = w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist', [DEFAULT_QOS])
    for k in range(1000):
        t = Twist(); t.linear.x = float(k)
        w.write(cid, k * 1000, serialize_message(t))
    w.flush()                      # 1000 messages in closed chunks
    for k in range(1000, 1010):    # ... and 10 in the chunk in progress
        t = Twist(); t.linear.x = float(k)
        w.write(cid, k * 1000, serialize_message(t))
    print('written', flush=True)
    time.sleep(60)
""")


def test_sigkilled_writer_leaves_complete_chunks_and_recover_finalises(tmp_path):
    bag = tmp_path / "crash"
    proc = subprocess.Popen([sys.executable, "-c", CRASHING_WRITER, str(bag)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert not (bag / "metadata.yaml").exists()
    reader = BagReader(bag)
    xs = [deserialize_message(m.data, type(_twist(0))).linear.x for m in reader.messages()]
    assert xs == [float(k) for k in range(1000)] and not reader.finalised
    with open(bag / "crash_0.mcap", "rb") as f:  # what the seeking readers make of it
        with pytest.raises(McapError):
            list(make_reader(f).iter_messages())
    recover(bag)
    assert _mcap_reader_counts(bag / "crash_0.mcap") == {"/cmd_vel": 1000}
    assert [m.linear.x for _, _, m in _anyreader_messages(bag)] == xs
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 1000 and "recovered" in info["custom_data"]


# ---------------------------------------------------------------------- real runs
TICKS = 60  # 3 simulated s at 20 Hz


#: what swarm_launch writes into the run directory before it starts the recorder there
RUN_DIR_FILES = {
    "scenario.yaml": "robots: {count: 2}\n",
    "robot_params.yaml": "{}\n",
    "launch.json": "{}\n",
    "logs/world_sim.log": "started\n",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, ros_env):
    """One lockstep run of 2 robots, recorded with the default image thinning into a run
    directory that already holds the launcher's files, ended by SIGINT."""
    return record_run(
        tmp_path_factory.mktemp("recorded"), ros_env, robots=2, duration=TICKS / 20.0, existing_files=RUN_DIR_FILES
    )


def test_the_bag_goes_beside_the_run_directory_files(recorded):
    names = {str(p.relative_to(recorded.bag)) for p in recorded.bag.rglob("*") if p.is_file()}
    assert names == set(RUN_DIR_FILES) | {"metadata.yaml", "bag_0.mcap"}
    assert all((recorded.bag / rel).read_text() == text for rel, text in RUN_DIR_FILES.items())


def test_the_recorder_refuses_a_directory_that_holds_a_bag(tmp_path, ros_env):
    for existing in ("old_0.mcap", "metadata.yaml"):
        target = tmp_path / existing.split(".")[0]
        target.mkdir()
        (target / existing).write_text("")
        proc = subprocess.run(
            [*record_command(), "--output", str(target)], env=ros_env, capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2 and "already holds a bag" in proc.stderr and existing in proc.stderr
        assert sorted(p.name for p in target.iterdir()) == [existing]


def test_sigint_finalises_a_bag_both_readers_open(recorded):
    assert recorded.recorder_rc == 0, recorded.recorder_err[-3000:]
    assert "swarm_record:" in recorded.recorder_out and "Traceback" not in recorded.recorder_err
    bag = recorded.bag
    assert (bag / "metadata.yaml").exists()
    counts = _mcap_reader_counts(bag / "bag_0.mcap")
    decoded = _anyreader_messages(bag)
    assert len(decoded) == sum(counts.values())
    assert BagReader(bag).scan().finalised


def test_bag_has_every_topic_of_the_design_with_its_type(recorded):
    reader = BagReader(recorded.bag).scan()
    types = reader.topic_types()
    for name, spec in expected_topics(2).items():
        if spec.required or name in types:
            assert types.get(name) == spec.type, name


def test_counts_match_what_the_nodes_published(recorded):
    summary = recorded.summary
    ticks = summary["ticks"]
    assert ticks == TICKS and all(r["late_ticks"] == 0 for r in summary["robots"])
    counts = BagReader(recorded.bag).counts()
    meta = yaml.safe_load((recorded.bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"] if t["message_count"]
    } == dict(counts)
    # world_sim: /clock and ground truth once per tick plus the final state, markers every 0.1 s,
    # /diagnostics every simulated second
    assert counts["/clock"] == counts["/world/robots"] == counts["/world/targets"] == ticks + 1
    world_reports = sum(
        any(s.name == "world_sim" for s in deserialize_message(m.data, DiagnosticArray).status)
        for m in BagReader(recorded.bag).messages(["/diagnostics"])  # the robots' nodes and connection reports too
    )
    assert counts["/world/markers"] == math.ceil(ticks / 2) and world_reports == math.ceil(ticks / 20)
    every = ImagePolicy.parse("every:10").every
    for i, robot in enumerate(summary["robots"]):
        ns = f"/robot_{i}"
        for rel in ("ir/sweep", "camera/camera_info", "wheels/state"):
            assert counts[f"{ns}/{rel}"] == ticks, rel
        assert counts[f"{ns}/camera/image_raw"] == math.ceil(ticks / every)  # thinned by default
        assert counts[f"{ns}/wheels/command"] == robot["commands"] == ticks
        for rel in (
            "ir/scan",
            "camera/features",
            "observation/neighbors",
            "observation/targets",
            "tracking/neighbors",
            "tracking/target",
            "interaction/goal",
            "odom",
            "tracking/target_estimate",
            "cmd_vel",
        ):
            assert counts[f"{ns}/{rel}"] == ticks, rel  # one output per tick (docs/architecture.md §4)
        # each of the eight nodes reports its counters every 20 ticks (among other statuses)
        reports = Counter()
        for m in BagReader(recorded.bag).messages(["/diagnostics"]):  # the standard topic, by hardware_id
            for status in deserialize_message(m.data, DiagnosticArray).status:
                if status.hardware_id == ns[1:] and any(v.key == "ticks" for v in status.values):
                    reports[status.name] += 1
        assert len(reports) == 8 and set(reports.values()) == {ticks // 20}, reports
    left_out = yaml.safe_load(meta["custom_data"]["swarm_tracking"])["left_out"]
    assert left_out == {f"/robot_{i}/camera/image_raw": ticks - math.ceil(ticks / every) for i in range(2)}
    with open(recorded.bag / "bag_0.mcap", "rb") as f:
        record = next(m for m in make_reader(f).iter_metadata() if m.name == "swarm_tracking")
    assert record.metadata["images"] == "every:10"


def test_log_times_are_the_tick_stamps(recorded):
    """Log times are the messages' own stamps (bag/log_time.py), whatever the load."""
    topics = ["/robot_0/cmd_vel", "/robot_0/interaction/goal", "/robot_0/camera/image_raw", "/clock", "/world/markers"]
    messages = read_messages(recorded.bag, topics)
    ticks = [k * 50_000_000 for k in range(TICKS)]
    if stamp_rule(BagReader(recorded.bag).scan().topics["/robot_0/cmd_vel"].type) != "none":  # TwistStamped
        assert [m.log_time for m in messages if m.topic == "/robot_0/cmd_vel"] == ticks
    assert [m.log_time for m in messages if m.topic == "/robot_0/interaction/goal"] == ticks
    assert [m.log_time for m in messages if m.topic == "/clock"] == ticks + [TICKS * 50_000_000]
    assert [m.log_time for m in messages if m.topic.endswith("image_raw")] == ticks[::10]
    markers = [m.log_time for m in messages if m.topic == "/world/markers"]  # their first marker's stamp
    assert markers and set(markers) <= set(ticks + [TICKS * 50_000_000])
    assert {b - a for a, b in zip(markers, markers[1:])} == {100_000_000}


#: simulated s of a run whose recorder is stopped mid-run: the world never gets there, record_run
#: stops it (SIGINT) once the recorder has ended, so the run costs only the ticks it needs
UNREACHED_DURATION = 3600.0


def test_sigint_mid_run_finalises_the_bag(tmp_path, ros_env):
    """Ctrl-C while the world still runs: the recorder stops subscribing, writes what it has and
    finalises; both readers open the bag and see the same messages, a prefix of the run."""
    # the world must still be running when the recorder is done (after SIGINT it drains for up
    # to 5 s): a duration it cannot reach, and record_run stops it once the recorder has ended
    run = record_run(
        tmp_path,
        ros_env,
        robots=1,
        duration=UNREACHED_DURATION,
        kill_recorder_after=3.0,
        kill_signal=signal.SIGINT,
        record_args=["--images", "none"],
    )
    assert run.recorder_rc == 0, run.recorder_err[-3000:]
    assert "swarm_record:" in run.recorder_out and "Traceback" not in run.recorder_err
    bag = run.bag
    assert (bag / "metadata.yaml").exists() and BagReader(bag).scan().finalised
    counts = _mcap_reader_counts(bag / "bag_0.mcap")
    assert len(_anyreader_messages(bag)) == sum(counts.values()) > 0
    clocks = [m.log_time for m in read_messages(bag, ["/clock"])]
    assert clocks == [k * 50_000_000 for k in range(len(clocks))] and 0 < len(clocks) <= run.summary["ticks"]
    assert run.world_rc == 130, "the world ran on after the recorder, until record_run stopped it"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(counts.values())


def _mcap_streamed(file: Path) -> list[tuple[str, int, bytes]]:
    """mcap's own non-seeking reader on a (crashed) file: the messages of its complete chunks."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    out, channels = [], {}
    with open(file, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    out.append((channels[record.channel_id], record.log_time, bytes(record.data)))
        except Exception:  # noqa: BLE001 - the crash point
            pass
    return out


def test_sigkill_of_the_recorder_at_a_random_moment_loses_nothing_after_recover(tmp_path, ros_env):
    """Issue 11.4, "Recorder crash": SIGKILL of the real swarm_record at a random moment of a
    real run. The file it leaves has no footer; after ``swarm_bag recover`` every message of
    its complete chunks (what mcap's own stream reader finds in the crashed file) reads back,
    bytes and times, with mcap's seeking reader and with rosbags."""
    import random
    import shutil

    moment = random.Random().uniform(0.3, 4.0)
    run = record_run(tmp_path, ros_env, robots=1, duration=UNREACHED_DURATION, kill_recorder_after=moment)
    assert run.recorder_rc == -signal.SIGKILL, f"killed {moment:.2f} s after ready"
    bag = run.bag
    assert not (bag / "metadata.yaml").exists()
    crashed = tmp_path / "crashed.mcap"
    shutil.copy(bag / "bag_0.mcap", crashed)
    before = _mcap_streamed(crashed)
    reader = BagReader(bag)
    survived = list(reader.messages())
    assert not reader.finalised and len(survived) == len(before) > 0, f"killed {moment:.2f} s after ready"
    clocks = [m.log_time for m in survived if m.topic == "/clock"]
    assert clocks == [k * 50_000_000 for k in range(len(clocks))] and len(clocks) <= run.summary["ticks"]
    assert run.world_rc == 130, "the world ran on after the recorder, until record_run stopped it"
    tool = [sys.executable, "-m", "swarm_tracking.bag.cli"]
    done = subprocess.run([*tool, "recover", str(bag)], capture_output=True, text=True, timeout=120, env=ros_env)
    assert done.returncode == 0 and "recovered" in done.stdout, done.stderr
    with open(bag / "bag_0.mcap", "rb") as f:
        found = make_reader(f).iter_messages(log_time_order=False)
        seeking = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in found]
    assert sorted(seeking) == sorted(before)
    from rosbags.rosbag2 import Reader

    with Reader(bag) as rb:
        via_rosbags = [(conn.topic, ts, bytes(raw)) for conn, ts, raw in rb.messages()]
    assert sorted(via_rosbags) == sorted(before)
    assert len(_anyreader_messages(bag)) == len(before)  # and they deserialize
    info = subprocess.run([*tool, "info", str(bag)], capture_output=True, text=True, timeout=60, env=ros_env)
    assert f"Messages:          {len(before)}" in info.stdout and "State:             finished" in info.stdout
    assert clean_fastdds_shm(keep=set(os.listdir("/dev/shm"))) == []
