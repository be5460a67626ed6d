"""Tests of :mod:`oneshot_lerobot.bags.reader` on real bags: the shared fixtures, copies of them, BagWriter bags.

The rosbag2 ``cdr_test`` fixtures embed their type definitions (sqlite3 schema 4 ``message_definitions``, MCAP
``ros2msg`` schemas). Bags without them (what Humble's sqlite3 storage writes) are made here from copies of the
fixtures: the sqlite3 copy loses its ``message_definitions`` table, the MCAP copy is rewritten with empty
schemas. Those are the bags that need the ``.msg`` files in ``tests/bags/msgs``.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from oneshot_lerobot.bags.reader import (
    BagReadError,
    MissingTypeError,
    check_types,
    deserialize,
    load_msg_definitions,
    msg_type_name,
    open_bag,
    opened_bag,
)
from oneshot_lerobot.bags.writer import BagFormat, BagWriter
from tests.conftest import SHARED_FIXTURES

BAGS = SHARED_FIXTURES / "bags"
CDR_TEST = {"mcap": BAGS / "rosbag2_cdr_test_mcap", "sqlite3": BAGS / "rosbag2_cdr_test_sqlite3"}
STORAGE_FILE = {"mcap": "cdr_test_0.mcap", "sqlite3": "cdr_test_0.db3"}
HUMAN_POSE = BAGS / "human_pose_demo_ros1.bag"
MSGS = Path(__file__).parent / "msgs"
BASIC_MSG = MSGS / "test_msgs" / "msg" / "BasicTypes.msg"
ARRAYS_MSG = MSGS / "test_msgs" / "msg" / "Arrays.msg"
MSG_DEFS = (BASIC_MSG, ARRAYS_MSG)

ARRAYS = "test_msgs/msg/Arrays"
BASIC = "test_msgs/msg/BasicTypes"
TEST_MSGS_TYPES = (ARRAYS, BASIC, "test_msgs/msg/Constants", "test_msgs/msg/Defaults")
CDR_COUNTS = {"/test_topic": 3, "/array_topic": 4}
CDR_TOTAL = 7
BASIC_INT32 = 123  # what rosbag2's test wrote into every BasicTypes message
ARRAY_STRINGS = ["Complex Hello1", "Complex Hello2", "Complex Hello3"]

HUMAN_POSE_COUNT = 1178
HUMAN_POSE_RATE_HZ = 194.0
RATE_TOLERANCE_HZ = 5.0
FORMATS: tuple[BagFormat, ...] = ("ros1", "mcap", "sqlite3")

# MCAP records (https://mcap.dev/spec): opcode, then a uint64 length, then the content.
MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_DATA_END = 0x01, 0x02, 0x03, 0x04, 0x05, 0x0F


# ---------------------------------------------------------------------------------------------- helpers


def copy_folder(src: Path, dst: Path) -> Path:
    """Copy a (read-only) fixture folder into a writable one; file modes are not copied."""
    dst.mkdir(parents=True)
    for file in src.iterdir():
        shutil.copyfile(file, dst / file.name)
    return dst


def copy_file(src: Path, dst: Path) -> Path:
    shutil.copyfile(src, dst)
    return dst


def sqlite_without_definitions(tmp_path: Path) -> Path:
    """The sqlite3 fixture as Humble writes it: schema 3, no ``message_definitions`` table."""
    bag = copy_folder(CDR_TEST["sqlite3"], tmp_path / "cdr_sqlite3_nodefs")
    with sqlite3.connect(bag / STORAGE_FILE["sqlite3"]) as db:
        db.execute("DROP TABLE message_definitions")
        db.execute("UPDATE schema SET schema_version = 3")
    db.close()
    return bag


def _mcap_string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


def _mcap_record(op: int, content: bytes) -> bytes:
    return struct.pack("<BQ", op, len(content)) + content


def mcap_without_definitions(tmp_path: Path) -> Path:
    """The MCAP fixture rewritten with empty schemas (encoding ``""``, no data) and no summary section.

    Same topics, types, QoS metadata, log times and payload bytes as the original.
    """
    src = CDR_TEST["mcap"]
    bag = tmp_path / "cdr_mcap_nodefs"
    bag.mkdir()
    shutil.copyfile(src / "metadata.yaml", bag / "metadata.yaml")
    with AnyReader([src]) as reader:
        connections = sorted(reader.connections, key=lambda c: c.id)
        messages = [(conn.id, log_ns, bytes(raw)) for conn, log_ns, raw in reader.messages()]
        qos = {conn.id: _fixture_qos(src, conn.topic) for conn in connections}
    out = bytearray(MCAP_MAGIC)
    out += _mcap_record(OP_HEADER, _mcap_string("ros2") + _mcap_string(""))
    schema_ids: dict[str, int] = {}
    for conn in connections:
        if conn.msgtype not in schema_ids:
            schema_ids[conn.msgtype] = len(schema_ids) + 1
            schema = struct.pack("<H", schema_ids[conn.msgtype]) + _mcap_string(conn.msgtype)
            out += _mcap_record(OP_SCHEMA, schema + _mcap_string("") + struct.pack("<I", 0))
        metadata = _mcap_string("offered_qos_profiles") + _mcap_string(qos[conn.id])
        channel = struct.pack("<HH", conn.id, schema_ids[conn.msgtype]) + _mcap_string(conn.topic)
        channel += _mcap_string("cdr") + struct.pack("<I", len(metadata)) + metadata
        out += _mcap_record(OP_CHANNEL, channel)
    for sequence, (channel_id, log_ns, raw) in enumerate(messages):
        out += _mcap_record(OP_MESSAGE, struct.pack("<HIQQ", channel_id, sequence, log_ns, log_ns) + raw)
    out += _mcap_record(OP_DATA_END, struct.pack("<I", 0))
    out += _mcap_record(OP_FOOTER, struct.pack("<QQI", 0, 0, 0))  # no summary: readers scan the data
    out += MCAP_MAGIC
    (bag / STORAGE_FILE["mcap"]).write_bytes(bytes(out))
    return bag


def _fixture_qos(bag: Path, topic: str) -> str:
    """The offered_qos_profiles string metadata.yaml gives ``topic`` (readers match storage against it)."""
    import yaml

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for entry in info["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == topic:
            return entry["topic_metadata"]["offered_qos_profiles"]
    raise AssertionError(f"{topic} not in {bag}/metadata.yaml")


WITHOUT_DEFINITIONS = {"mcap": mcap_without_definitions, "sqlite3": sqlite_without_definitions}


def read_all(reader: AnyReader) -> dict[str, list[object]]:
    """Every message of the bag, deserialized, by topic."""
    out: dict[str, list[object]] = {}
    for conn, _log_ns, raw in reader.messages():
        out.setdefault(conn.topic, []).append(deserialize(reader, conn, raw))
    return out


def assert_cdr_test_contents(messages: dict[str, list[object]]) -> None:
    assert {topic: len(msgs) for topic, msgs in messages.items()} == CDR_COUNTS
    for msg in messages["/test_topic"]:
        assert msg.int32_value == BASIC_INT32
        assert msg.bool_value is False
    for msg in messages["/array_topic"]:
        assert msg.string_values == ARRAY_STRINGS
        np.testing.assert_array_equal(msg.bool_values, [True, False, True])
        np.testing.assert_allclose(msg.float64_values_default, [3.1415, 0.0, -3.1415])
        assert msg.string_values_default == ["", "max value", "min value"]
        assert len(msg.basic_types_values) == 3 and len(msg.defaults_values) == 3
        assert msg.defaults_values[0].int32_value == -30000  # Defaults carries its default values
        assert msg.alignment_check == 0


def assert_one_line(err: BaseException, *needles: str) -> str:
    text = str(err)
    assert "\n" not in text and "Traceback" not in text
    for needle in needles:
        assert needle in text, (needle, text)
    return text


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_cdr_test_fixture_reads_with_its_embedded_definitions(storage: str) -> None:
    with opened_bag(CDR_TEST[storage]) as reader:
        check_types(reader)
        assert {c.topic: c.msgtype for c in reader.connections} == {"/test_topic": BASIC, "/array_topic": ARRAYS}
        assert reader.message_count == CDR_TOTAL
        assert_cdr_test_contents(read_all(reader))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bare_storage_file_opens(storage: str) -> None:
    with opened_bag(CDR_TEST[storage] / STORAGE_FILE[storage]) as reader:
        check_types(reader)
        assert_cdr_test_contents(read_all(reader))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_msg_files_match_the_definitions_the_fixture_embeds(storage: str) -> None:
    parsed = load_msg_definitions(MSG_DEFS)
    assert sorted(parsed) == sorted(TEST_MSGS_TYPES)
    ours = get_typestore(Stores.EMPTY)
    ours.register(parsed)  # registering is what gives the constants-only Constants its padding field
    with opened_bag(CDR_TEST[storage]) as reader:
        for msgtype in TEST_MSGS_TYPES:
            assert ours.fielddefs[msgtype] == reader.typestore.fielddefs[msgtype], msgtype


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_without_definitions_names_the_missing_types(tmp_path: Path, storage: str) -> None:
    bag = WITHOUT_DEFINITIONS[storage](tmp_path)
    with opened_bag(bag) as reader:
        assert all(not c.msgdef.data for c in reader.connections)  # really no embedded definitions
        with pytest.raises(MissingTypeError) as info:
            check_types(reader)
        check_types(reader, topics={"/not_in_this_bag"})  # only the topics asked for are checked
    assert info.value.path == bag
    assert dict(info.value.missing) == {ARRAYS: "/array_topic", BASIC: "/test_topic"}
    assert_one_line(
        info.value,
        f"bag {bag} uses message types",
        "test_msgs/msg/Arrays (topic /array_topic)",
        "test_msgs/msg/BasicTypes (topic /test_topic)",
        "add their .msg files to the recipe's `msg_definitions:` (or pass --msg-def FILE)",
    )


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_without_definitions_reads_with_msg_files(tmp_path: Path, storage: str) -> None:
    bag = WITHOUT_DEFINITIONS[storage](tmp_path)
    with opened_bag(bag, MSG_DEFS) as reader:
        check_types(reader)
        assert reader.message_count == CDR_TOTAL
        assert_cdr_test_contents(read_all(reader))
    with opened_bag(bag, [MSGS]) as reader:  # a folder stands for the definition files below it
        check_types(reader)
        assert sum(len(v) for v in read_all(reader).values()) == CDR_TOTAL


def test_a_missing_nested_type_is_named(tmp_path: Path) -> None:
    bag = sqlite_without_definitions(tmp_path)
    with opened_bag(bag, [str(ARRAYS_MSG)]) as reader:  # Arrays (with Constants, Defaults) but no BasicTypes
        with pytest.raises(MissingTypeError) as info:
            check_types(reader)
        check_types(reader, topics=set())
    assert info.value.missing[0][0] == BASIC
    assert_one_line(info.value, "message type test_msgs/msg/BasicTypes (topic", "add its .msg file")


def test_a_wrong_msg_file_fails_at_deserialization_naming_the_topic(tmp_path: Path) -> None:
    bag = sqlite_without_definitions(tmp_path)
    wrong = tmp_path / "defs" / "test_msgs" / "msg" / "BasicTypes.msg"
    wrong.parent.mkdir(parents=True)
    wrong.write_text("int32 only_field\n")
    with opened_bag(bag, [wrong, ARRAYS_MSG]) as reader:
        check_types(reader)  # the type is defined; only its bytes will tell it is the wrong one
        conn, _log_ns, raw = next(m for m in reader.messages() if m[0].topic == "/test_topic")
        with pytest.raises(BagReadError) as info:
            deserialize(reader, conn, raw)
    assert_one_line(info.value, "cannot deserialize a test_msgs/msg/BasicTypes message on /test_topic", "must match")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_embedded_definitions_win_over_msg_files(tmp_path: Path, storage: str) -> None:
    wrong = tmp_path / "defs" / "test_msgs" / "msg" / "BasicTypes.msg"
    wrong.parent.mkdir(parents=True)
    wrong.write_text("int32 only_field\n")
    with opened_bag(CDR_TEST[storage], [wrong]) as reader:  # the bag says what was recorded
        check_types(reader)
        assert_cdr_test_contents(read_all(reader))


def test_standard_types_fill_a_bag_without_definitions(tmp_path: Path) -> None:
    """A Humble-style sqlite3 bag of standard types needs no .msg files: the standard typestore has them."""
    bag = tmp_path / "std"
    with BagWriter(bag, "sqlite3") as writer:
        writer.write_string("/note", log_ns=1, text="hello")
        writer.write_wrench("/ft", log_ns=2, stamp_ns=2, frame_id="ft", force=(1, 2, 3), torque=(4, 5, 6))
    with sqlite3.connect(bag / "std.db3") as db:
        db.execute("DROP TABLE message_definitions")
        db.execute("UPDATE schema SET schema_version = 3")
    db.close()
    with opened_bag(bag) as reader:
        assert all(not c.msgdef.data for c in reader.connections)
        check_types(reader)
        messages = read_all(reader)
    assert messages["/note"][0].data == "hello"
    assert messages["/ft"][0].wrench.torque.z == 6.0


def test_human_pose_ros1_fixture() -> None:
    with opened_bag(HUMAN_POSE) as reader:
        check_types(reader)
        assert [(c.topic, c.msgtype) for c in reader.connections] == [("/pose_data", "geometry_msgs/msg/Pose")]
        assert reader.message_count == HUMAN_POSE_COUNT
        log_times = []
        for conn, log_ns, raw in reader.messages():
            pose = deserialize(reader, conn, raw)
            log_times.append(log_ns)
        q = pose.orientation
        assert abs(np.linalg.norm([q.x, q.y, q.z, q.w]) - 1.0) < 1e-3
    rate = (len(log_times) - 1) / ((log_times[-1] - log_times[0]) * 1e-9)
    assert abs(rate - HUMAN_POSE_RATE_HZ) < RATE_TOLERANCE_HZ
    assert log_times == sorted(log_times)


def test_open_bag_returns_an_open_reader_the_caller_closes() -> None:
    reader = open_bag(str(HUMAN_POSE))
    try:
        assert reader.message_count == HUMAN_POSE_COUNT
    finally:
        reader.close()
    with opened_bag(HUMAN_POSE) as reader:
        pass
    assert reader.stack is None  # closed on exit


# ---------------------------------------------------------------------------------------------- errors


def test_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.bag"
    with pytest.raises(BagReadError) as info:
        open_bag(missing)
    assert_one_line(info.value, f"bag not found: {missing}", "metadata.yaml")


def test_folder_without_metadata(tmp_path: Path) -> None:
    folder = copy_folder(CDR_TEST["mcap"], tmp_path / "bag")
    (folder / "metadata.yaml").unlink()
    with pytest.raises(BagReadError) as info:
        open_bag(folder)
    assert_one_line(
        info.value, f"not a ROS2 bag folder: {folder} has no metadata.yaml", str(folder / "cdr_test_0.mcap")
    )
    empty_folder = tmp_path / "empty"
    empty_folder.mkdir()
    with pytest.raises(BagReadError) as info:
        open_bag(empty_folder)
    assert "storage file" not in assert_one_line(info.value, "has no metadata.yaml")


@pytest.mark.parametrize("fmt", FORMATS)
def test_empty_bag(tmp_path: Path, fmt: BagFormat) -> None:
    path = tmp_path / ("empty.bag" if fmt == "ros1" else "empty")
    with BagWriter(path, fmt):
        pass
    with pytest.raises(BagReadError) as info:
        open_bag(path)
    assert_one_line(info.value, f"bag has no messages: {path}")


def test_zero_byte_bag(tmp_path: Path) -> None:
    path = tmp_path / "zero.bag"
    path.write_bytes(b"")
    with pytest.raises(BagReadError) as info:
        open_bag(path)
    assert_one_line(info.value, f"cannot read bag {path}", "seems to be empty", "truncated or corrupt")


@pytest.mark.parametrize("fraction", [0.5, 0.01])
def test_truncated_ros1_bag(tmp_path: Path, fraction: float) -> None:
    data = HUMAN_POSE.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(BagReadError) as info:
        open_bag(cut)
    assert_one_line(info.value, f"cannot read bag {cut}", "truncated or corrupt", "rosbag reindex")


def test_truncated_bagwriter_ros1_bag(tmp_path: Path) -> None:
    path = tmp_path / "small.bag"
    with BagWriter(path, "ros1") as writer:
        for i in range(20):
            writer.write_string("/note", log_ns=i, text=f"message {i}")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagReadError) as info:
        open_bag(path)
    assert_one_line(info.value, f"cannot read bag {path}")


def test_corrupt_sqlite(tmp_path: Path) -> None:
    bag = copy_folder(CDR_TEST["sqlite3"], tmp_path / "bag")
    (bag / STORAGE_FILE["sqlite3"]).write_bytes(b"this is not a database" * 100)
    with pytest.raises(BagReadError) as info:
        open_bag(bag)
    text = assert_one_line(info.value, f"cannot read bag {bag}", "not a database", "truncated or corrupt")
    assert "reindex" not in text  # that hint is for ROS1 bags


def test_truncated_mcap(tmp_path: Path) -> None:
    bag = copy_folder(CDR_TEST["mcap"], tmp_path / "bag")
    storage = bag / STORAGE_FILE["mcap"]
    storage.write_bytes(storage.read_bytes()[:1000])
    with pytest.raises(BagReadError) as info:
        open_bag(bag)
    assert_one_line(info.value, f"cannot read bag {bag}")
    with pytest.raises(BagReadError):
        open_bag(storage)


def test_unknown_file_kind(tmp_path: Path) -> None:
    path = copy_file(HUMAN_POSE, tmp_path / "demo.txt")
    with pytest.raises(BagReadError) as info:
        open_bag(path)
    assert_one_line(info.value, f"not a bag file: {path}", ".mcap/.db3")


# ---------------------------------------------------------------------------------------------- .msg files


def test_msg_type_name_from_path_and_type_line(tmp_path: Path) -> None:
    assert msg_type_name(BASIC_MSG, BASIC_MSG.read_text()) == BASIC
    loose = tmp_path / "anything.msg"
    cases = (("# type: my_pkg/msg/Thing", "my_pkg/msg/Thing"), ("#type: my_pkg/Thing", "my_pkg/msg/Thing"))
    for line, expected in cases:
        loose.write_text(f"{line}\nfloat64 value\n")
        assert msg_type_name(loose, loose.read_text()) == expected
        assert list(load_msg_definitions([loose])) == [expected]


def test_msg_definition_errors(tmp_path: Path) -> None:
    missing = tmp_path / "pkg" / "msg" / "Gone.msg"
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([missing])
    assert_one_line(info.value, f"message definition not found: {missing}", "msg_definitions")

    loose = tmp_path / "Loose.msg"
    loose.write_text("float64 value\n")
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([loose])
    assert_one_line(info.value, f"cannot tell the message type of {loose}", "<pkg>/msg/<Name>.msg", "# type:")

    bad_line = tmp_path / "BadLine.msg"
    bad_line.write_text("# type: a/b/c/d\nfloat64 value\n")
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([bad_line])
    assert_one_line(info.value, "bad '# type:' line")

    garbage = tmp_path / "pkg" / "msg" / "Garbage.msg"
    garbage.parent.mkdir(parents=True)
    garbage.write_text("float64[ broken\n")
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([garbage])
    assert_one_line(info.value, f"cannot parse message definition {garbage}")

    other = tmp_path / "other" / "test_msgs" / "msg" / "BasicTypes.msg"
    other.parent.mkdir(parents=True)
    other.write_text("int32 only_field\n")
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([BASIC_MSG, other])
    assert_one_line(info.value, "test_msgs/msg/BasicTypes is defined twice with different fields", str(other))

    empty_dir = tmp_path / "no_defs"
    empty_dir.mkdir()
    with pytest.raises(BagReadError) as info:
        load_msg_definitions([empty_dir])
    assert_one_line(info.value, f"no .msg or .idl files below {empty_dir}")


def test_msg_definition_errors_surface_from_open_bag(tmp_path: Path) -> None:
    with pytest.raises(BagReadError) as info:
        open_bag(HUMAN_POSE, [tmp_path / "Nothing.msg"])
    assert_one_line(info.value, "message definition not found")


def test_idl_definitions(tmp_path: Path) -> None:
    idl = tmp_path / "Sample.idl"
    idl.write_text(
        "module my_pkg {\n  module msg {\n    struct Sample {\n"
        "      double value;\n      int32 count;\n    };\n  };\n};\n"
    )
    types = load_msg_definitions([idl])
    assert [name for name, _desc in types["my_pkg/msg/Sample"][1]] == ["value", "count"]
