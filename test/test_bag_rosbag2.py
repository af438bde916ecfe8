"""Bags that rosbag2 wrote (issue 12.8, issue 11.4): rosbag2's own test bags (test/data/rosbag2, a
5-file split bag and one of types not installed here) and a jazzy (metadata v9) split bag written
with the ``mcap`` writer exactly as rosbag2 lays it out (test/rosbag2_layout.py). Checked against
readers that are not ours: metadata.yaml as rosbag2 wrote it, ``mcap``'s seeking reader and
``rosbags``."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbag2_layout import Topic, jazzy_qos, write_rosbag2_bag

from swarm_tracking.bag import cli
from swarm_tracking.bag.qos import parse_profiles, profiles_yaml, replay_policy
from swarm_tracking.bag.reader import BagError, BagReader, bag_files
from swarm_tracking.bag.recover import info, recover, unfinished

DATA = Path(__file__).parent / "data" / "rosbag2"
WBAG = DATA / "wbag"
CDR_TEST = DATA / "cdr_test"


def _metadata_counts(bag: Path) -> dict[str, int]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def _rosbags_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return [(conn.topic, ts, bytes(raw)) for conn, ts, raw in reader.messages()]


def _mcap_seeking(file: Path) -> list[tuple[str, int, bytes]]:
    with open(file, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages(log_time_order=False)]


def _mcap_streamed(file: Path) -> list[tuple[str, int, bytes]]:
    """mcap's own streaming reader on a (possibly crashed) file: what its complete chunks hold."""
    out, channels = [], {}
    with open(file, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if hasattr(record, "topic") and hasattr(record, "message_encoding"):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    out.append((channels[record.channel_id], record.log_time, bytes(record.data)))
        except Exception:  # noqa: BLE001 - the crash point
            pass
    return out


# ---------------------------------------------------------------------- a jazzy v9 split bag
def _jazzy_types():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("float64 value\nstring unit", "uninstalled_msgs/msg/Reading"))
    return store


@pytest.fixture(scope="module")
def jazzy_bag(tmp_path_factory) -> Path:
    """3 files; a reliable String topic, a best-effort transient-local PointStamped topic and a
    topic of a type no package here provides."""
    store = _jazzy_types()

    def topic(name, typename, qos):
        msgdef = store.generate_msgdef(typename, ros_version=2)[0]
        return Topic(name, typename, msgdef, store.hash_rihs01(typename), [qos])

    topics = [
        topic("/chatter", "std_msgs/msg/String", jazzy_qos()),
        topic("/robot_0/goal", "geometry_msgs/msg/PointStamped", jazzy_qos("best_effort", "transient_local", 1)),
        topic("/sensor/reading", "uninstalled_msgs/msg/Reading", jazzy_qos()),
    ]
    String = store.types["std_msgs/msg/String"]
    Point = store.types["geometry_msgs/msg/Point"]
    PointStamped = store.types["geometry_msgs/msg/PointStamped"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Reading = store.types["uninstalled_msgs/msg/Reading"]
    messages = []
    for k in range(300):
        t = 1_700_000_000_000_000_000 + k * 10_000_000
        messages.append(("/chatter", t, bytes(store.serialize_cdr(String(f"hello {k}"), "std_msgs/msg/String"))))
        if k % 3 == 0:
            sec, nsec = divmod(t, 1_000_000_000)
            msg = PointStamped(Header(Time(sec, nsec), "map"), Point(float(k), 0.0, 0.0))
            messages.append(("/robot_0/goal", t, bytes(store.serialize_cdr(msg, "geometry_msgs/msg/PointStamped"))))
            msg = Reading(float(k), "m")
            messages.append(("/sensor/reading", t, bytes(store.serialize_cdr(msg, "uninstalled_msgs/msg/Reading"))))
    bag = tmp_path_factory.mktemp("jazzy") / "jazzy_bag"
    write_rosbag2_bag(bag, topics, messages, files=3)
    return bag


def test_jazzy_split_bag_layout_is_what_rosbags_reads(jazzy_bag):
    """The fixture is a valid rosbag2 v9 bag by a reader that is not ours."""
    got = _rosbags_messages(jazzy_bag)
    assert len(got) == 500 and Counter(t for t, _, _ in got) == _metadata_counts(jazzy_bag)


def test_reader_reads_every_file_of_a_jazzy_split_bag_in_order(jazzy_bag):
    reader = BagReader(jazzy_bag)
    got = [(m.topic, m.log_time, m.data) for m in reader.messages()]
    assert [p.name for p in reader.files] == ["jazzy_bag_0.mcap", "jazzy_bag_1.mcap", "jazzy_bag_2.mcap"]
    assert sorted(got) == sorted(_rosbags_messages(jazzy_bag))
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)  # file after file, in split order
    assert [s.messages for s in reader.states] == [167, 167, 166] and reader.finalised
    assert reader.topics["/robot_0/goal"].type_description_hash.startswith("RIHS01_")


def test_qos_in_both_encodings(jazzy_bag):
    reader = BagReader(jazzy_bag).scan()
    # v9 strings, from the channel metadata (a YAML string) and from metadata.yaml (a YAML list)
    assert replay_policy(reader.topics["/chatter"].offered_qos_profiles) == (True, False, 10)
    assert replay_policy(reader.topics["/robot_0/goal"].offered_qos_profiles) == (False, True, 10)
    meta = yaml.safe_load((jazzy_bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    listed = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    assert replay_policy(listed["/robot_0/goal"]) == (False, True, 10)
    # v8 integers, as rosbag2 wrote them into cdr_test (reliability 1 = reliable, durability 1 = transient local)
    old = yaml.safe_load((CDR_TEST / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    v8 = old["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert isinstance(v8, str) and replay_policy(v8) == (True, True, 10)
    assert parse_profiles(profiles_yaml(v8))[0]["reliability"] == "reliable"  # re-encoded as v9
    best_effort_v8 = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2"
    assert replay_policy(best_effort_v8) == (False, False, 10)
    assert replay_policy("") == (True, False, 10) and replay_policy("not: [yaml") == (True, False, 10)


# ---------------------------------------------------------------------- rosbag2's own bags
def test_reader_reads_all_five_files_of_rosbag2s_split_test_bag():
    reader = BagReader(WBAG)
    got = [(m.topic, m.log_time, m.data) for m in reader.messages()]
    assert len(reader.files) == 5 and len(got) == 6074
    assert Counter(t for t, _, _ in got) == _metadata_counts(WBAG)
    assert sorted(got) == sorted(_rosbags_messages(WBAG))


def test_bag_files_follow_metadata_then_natural_order(tmp_path):
    bag = tmp_path / "b"
    shutil.copytree(WBAG, bag)
    (bag / "metadata.yaml").unlink()
    (bag / "wbag_4.mcap").rename(bag / "wbag_10.mcap")
    assert [p.name for p in bag_files(bag)] == [
        "wbag_0.mcap",
        "wbag_1.mcap",
        "wbag_2.mcap",
        "wbag_3.mcap",
        "wbag_10.mcap",
    ]
    with pytest.raises(BagError):
        bag_files(tmp_path / "missing")


def test_report_loader_reads_every_file_of_a_split_bag():
    from swarm_tracking.report.load import load_run

    run = load_run(WBAG)
    assert {t: v["count"] for t, v in run.topics.items()} == _metadata_counts(WBAG)
    assert len(run.files) == 5 and not run.truncated


def test_report_loader_notes_an_uninstalled_type_once(jazzy_bag, monkeypatch):
    from swarm_tracking.report import load

    monkeypatch.setitem(load.EXTRACTORS, "uninstalled_msgs/msg/Reading", lambda msg: (0, {}))
    run = load.load_run(jazzy_bag)
    notes = [n for n in run.notes if "uninstalled_msgs/msg/Reading" in n]
    assert len(notes) == 1 and "not installed" in notes[0] and run.topics["/sensor/reading"]["count"] == 100


def test_info_prints_what_ros2_bag_info_prints(capsys):
    assert cli.main(["info", str(WBAG)]) == 0
    out = capsys.readouterr().out
    for name in ("wbag_0.mcap", "wbag_4.mcap", "Messages:          6074", "Compression:", "Duration:"):
        assert name in out
    assert "Topic: AAA | Type: std_msgs/msg/String | Count: 804 | Serialization Format: cdr" in out
    data = info(CDR_TEST)
    assert data["messages"] == 7 and {t["name"]: t["type"] for t in data["topics"]} == {
        "/array_topic": "test_msgs/msg/Arrays",
        "/test_topic": "test_msgs/msg/BasicTypes",
    }
    assert cli.main(["info", "/nonexistent/bag"]) == 2 and "no such bag" in capsys.readouterr().err


def test_recover_leaves_a_finished_rosbag2_bag_alone(tmp_path, capsys):
    bag = tmp_path / "wbag"
    shutil.copytree(WBAG, bag)
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    assert unfinished(bag) == []
    assert cli.main(["recover", str(bag)]) == 0 and "nothing to recover" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


@pytest.mark.parametrize("source", ["wbag", "jazzy"])
def test_recover_a_crashed_split_bag(source, jazzy_bag, tmp_path):
    """A writer killed while writing the last file of a split bag: that file lost its summary
    and the end of its last chunk, and metadata.yaml is stale (it names only the files before).
    After recover every file opens with mcap's seeking reader and the bag with rosbags, holding
    every message of the complete chunks (mcap's own stream reader on the crashed file)."""
    src = WBAG if source == "wbag" else jazzy_bag
    bag = tmp_path / src.name
    shutil.copytree(src, bag)
    files = bag_files(bag)
    last = files[-1]
    with open(last, "rb") as f:
        chunk = max(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = last.read_bytes()
    last.write_bytes(data[: chunk.chunk_start_offset + chunk.chunk_length // 2])  # the last chunk torn, no summary
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = [p.name for p in files[:-1]]
    meta_path.write_text(yaml.safe_dump(meta))
    expected = [m for f in files[:-1] for m in _mcap_seeking(f)] + _mcap_streamed(last)
    assert len(_mcap_streamed(last)) < len(_mcap_seeking(src / last.name))
    assert source == "wbag" or len(_mcap_streamed(last)) > 0  # wbag_4.mcap has one chunk, the jazzy bag several
    assert unfinished(bag) == [f"{last.name}: not finished (no footer)", "metadata.yaml names other files"]
    kept = {f.name: f.read_bytes() for f in files[:-1]}

    recover(bag)

    assert unfinished(bag) == []
    assert {f.name: f.read_bytes() for f in files[:-1]} == kept  # finished files untouched
    assert sorted(m for f in files for m in _mcap_seeking(f)) == sorted(expected)
    assert sorted(_rosbags_messages(bag)) == sorted(expected)
    info_after = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    assert info_after["version"] == 9 and info_after["relative_file_paths"] == [f.name for f in files]
    assert info_after["message_count"] == len(expected) and "recovered" in info_after["custom_data"]
    assert sum(_metadata_counts(bag).values()) == len(expected)


def test_recover_into_another_directory_and_a_bag_without_metadata(tmp_path):
    bag = tmp_path / "nometa"
    shutil.copytree(WBAG, bag)
    (bag / "metadata.yaml").unlink()
    out = recover(bag, tmp_path / "out")
    assert sorted(_rosbags_messages(out)) == sorted(_rosbags_messages(WBAG))
    assert not (bag / "metadata.yaml").exists()


def test_the_launchers_end_of_run_recovers_only_an_unfinished_bag(tmp_path):
    """swarm_launch calls recover_if_unfinished on its run directory: a run dir with a killed
    recorder's bag is made whole, a finished bag and a run without a bag are left alone."""
    from swarm_tracking.bag.recover import recover_if_unfinished

    run = tmp_path / "run"
    shutil.copytree(WBAG, run)
    (run / "launch.json").write_text("{}")
    assert recover_if_unfinished(run) is None
    data = (run / "wbag_2.mcap").read_bytes()
    (run / "wbag_2.mcap").write_bytes(data[: len(data) - 100])  # the summary's end lost
    note = recover_if_unfinished(run)
    assert note and "wbag_2.mcap: not finished" in note and "6074 messages" in note
    assert unfinished(run) == [] and sorted(_rosbags_messages(run)) == sorted(_rosbags_messages(WBAG))
    (tmp_path / "empty").mkdir()
    assert recover_if_unfinished(tmp_path / "empty") is None
