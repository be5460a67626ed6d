"""Round-trip tests of :mod:`oneshot_lerobot.bags.writer`: real bags in ``tmp_path``, reread with AnyReader."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag1, ConnectionExtRosbag2, QosDurability

from oneshot_lerobot.bags.writer import BagExistsError, BagFormat, BagWriter, Transform

FORMATS: tuple[BagFormat, ...] = ("ros1", "mcap", "sqlite3")
T0_NS = 1_700_000_000_123_456_789
PERIOD_NS = 33_333_333
STAMP_LAG_NS = 5_000_000  # header stamps precede log times, so the test can tell them apart
HEIGHT, WIDTH = 4, 5
N_RGB, N_DEPTH, N_TF = 3, 2, 2
TF_MD5_ROS1 = "94810edda583a504dfda3829e70d7eec"  # md5sum of tf2_msgs/TFMessage in ROS1 noetic
K = np.array([[600.0, 0.0, 320.5], [0.0, 601.0, 240.25], [0.0, 0.0, 1.0]])
D = (0.1, -0.2, 0.001, 0.002, 0.03)
JOINTS = ("joint_1", "joint_2", "joint_3")
HALF_SQRT2 = 0.5**0.5

EXPECTED_TYPES = {
    "/camera/color/image_raw": "sensor_msgs/msg/Image",
    "/camera/depth/image_raw": "sensor_msgs/msg/Image",
    "/camera/color/camera_info": "sensor_msgs/msg/CameraInfo",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/annotations": "std_msgs/msg/String",
    "/ft_sensor/wrench": "geometry_msgs/msg/WrenchStamped",
    "/joint_states": "sensor_msgs/msg/JointState",
}
EXPECTED_COUNTS = {
    "/camera/color/image_raw": N_RGB,
    "/camera/depth/image_raw": N_DEPTH,
    "/camera/color/camera_info": 1,
    "/tf": N_TF,
    "/tf_static": 1,
    "/annotations": 1,
    "/ft_sensor/wrench": 1,
    "/joint_states": 1,
}


def bag_path(tmp_path: Path, fmt: BagFormat, stem: str = "demo") -> Path:
    """ROS1 bags are files, ROS2 bags are folders."""
    return tmp_path / (f"{stem}.bag" if fmt == "ros1" else stem)


def rgb_frame(i: int) -> np.ndarray:
    return ((np.arange(HEIGHT * WIDTH * 3, dtype=np.int64) * 7 + i * 11) % 256).astype(np.uint8).reshape(
        HEIGHT, WIDTH, 3
    )


def depth_frame(i: int) -> np.ndarray:
    # values above 255 so that byte order and the 2-byte step matter
    return (np.arange(HEIGHT * WIDTH, dtype=np.int64) * 3001 + i * 17 + 250).astype(np.uint16).reshape(HEIGHT, WIDTH)


def log_ns(i: int) -> int:
    return T0_NS + i * PERIOD_NS


def write_demo(bag: BagWriter) -> None:
    """Write one of everything, interleaved by time like a recording."""
    static = [
        Transform(T0_NS, "world", "base_link", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0)),
        Transform(T0_NS, "base_link", "camera_link", (0.5, 0.0, 1.2), (0.0, HALF_SQRT2, 0.0, HALF_SQRT2)),
    ]
    bag.write_tf("/tf_static", log_ns=log_ns(0), transforms=static)
    bag.write_camera_info(
        "/camera/color/camera_info",
        log_ns=log_ns(0),
        stamp_ns=log_ns(0) - STAMP_LAG_NS,
        frame_id="camera_color_optical_frame",
        width=WIDTH,
        height=HEIGHT,
        K=K,
        D=D,
    )
    bag.write_string("/annotations", log_ns=log_ns(0), text="scoop: approach ✓")
    for i in range(N_RGB):
        bag.write_image(
            "/camera/color/image_raw",
            log_ns=log_ns(i),
            stamp_ns=log_ns(i) - STAMP_LAG_NS,
            frame_id="camera_color_optical_frame",
            image=rgb_frame(i),
            encoding="rgb8",
        )
        if i < N_DEPTH:
            bag.write_image(
                "/camera/depth/image_raw",
                log_ns=log_ns(i),
                stamp_ns=log_ns(i) - STAMP_LAG_NS,
                frame_id="camera_depth_optical_frame",
                image=depth_frame(i),
                encoding="16UC1",
            )
        if i < N_TF:
            bag.write_tf(
                "/tf",
                log_ns=log_ns(i),
                transforms=[
                    Transform(log_ns(i) - STAMP_LAG_NS, "base_link", "tool0", (0.4, 0.01 * i, 0.2), (0, 0, 0, 1))
                ],
            )
    bag.write_wrench(
        "/ft_sensor/wrench",
        log_ns=log_ns(1),
        stamp_ns=log_ns(1) - STAMP_LAG_NS,
        frame_id="ft_sensor",
        force=np.array([1.5, -2.0, 9.81]),
        torque=[0.1, 0.2, -0.3],
    )
    bag.write_joint_state(
        "/joint_states",
        log_ns=log_ns(2),
        stamp_ns=log_ns(2) - STAMP_LAG_NS,
        names=JOINTS,
        position=[0.1, -0.5, 1.0],
        velocity=np.zeros(3),
        effort=[],
    )


def read_bag(path: Path) -> tuple[dict[str, Any], dict[str, list[tuple[int, Any]]]]:
    """Return ({topic: connection}, {topic: [(log_ns, message), ...]})."""
    messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with AnyReader([path]) as reader:
        connections = {conn.topic: conn for conn in reader.connections}
        for conn, timestamp, raw in reader.messages():
            messages[conn.topic].append((timestamp, reader.deserialize(raw, conn.msgtype)))
    return connections, dict(messages)


def stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def image_array(msg: Any, dtype: type, channels: int) -> np.ndarray:
    """Rebuild an image honouring ``step`` (rows may be padded in general)."""
    itemsize = np.dtype(dtype).itemsize
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)
    pixels = rows[:, : msg.width * channels * itemsize].copy().view(np.dtype(dtype).newbyteorder("<"))
    shape = (msg.height, msg.width, channels) if channels > 1 else (msg.height, msg.width)
    return pixels.reshape(shape)


def field(msg: Any, name: str) -> Any:
    """CameraInfo matrices are ``K``/``D``/... in ROS1 and ``k``/``d``/... in ROS2."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.lower())


def no_partials(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if ".partial-" in p.name]


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        write_demo(bag)

    assert no_partials(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    if fmt == "ros1":
        assert path.is_file()
    else:
        assert path.is_dir()
        storage = "demo.mcap" if fmt == "mcap" else "demo.db3"
        assert sorted(p.name for p in path.iterdir()) == sorted(["metadata.yaml", storage])

    connections, messages = read_bag(path)
    assert {topic: conn.msgtype for topic, conn in connections.items()} == EXPECTED_TYPES
    assert {topic: len(msgs) for topic, msgs in messages.items()} == EXPECTED_COUNTS

    # header stamps vs log times
    for topic in ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/color/camera_info"):
        for t, msg in messages[topic]:
            assert stamp_ns(msg.header) == t - STAMP_LAG_NS
    assert [t for t, _ in messages["/camera/color/image_raw"]] == [log_ns(i) for i in range(N_RGB)]

    # pixel-exact images
    for i, (_, msg) in enumerate(messages["/camera/color/image_raw"]):
        assert (msg.encoding, msg.height, msg.width) == ("rgb8", HEIGHT, WIDTH)
        assert (msg.step, msg.is_bigendian) == (WIDTH * 3, 0)
        assert msg.header.frame_id == "camera_color_optical_frame"
        np.testing.assert_array_equal(image_array(msg, np.uint8, 3), rgb_frame(i))
    for i, (_, msg) in enumerate(messages["/camera/depth/image_raw"]):
        assert (msg.encoding, msg.step, msg.is_bigendian) == ("16UC1", WIDTH * 2, 0)
        np.testing.assert_array_equal(image_array(msg, np.uint16, 1), depth_frame(i))

    # camera info
    (_, info), = messages["/camera/color/camera_info"]
    assert (info.width, info.height, info.distortion_model) == (WIDTH, HEIGHT, "plumb_bob")
    np.testing.assert_array_equal(np.asarray(field(info, "K")).reshape(3, 3), K)
    np.testing.assert_array_equal(np.asarray(field(info, "D")), D)
    np.testing.assert_array_equal(np.asarray(field(info, "R")).reshape(3, 3), np.eye(3))
    np.testing.assert_array_equal(np.asarray(field(info, "P")).reshape(3, 4), np.hstack([K, np.zeros((3, 1))]))

    # tf and tf_static
    (t_static, tf_static), = messages["/tf_static"]
    assert t_static == log_ns(0)
    assert [(x.header.frame_id, x.child_frame_id) for x in tf_static.transforms] == [
        ("world", "base_link"),
        ("base_link", "camera_link"),
    ]
    cam = tf_static.transforms[1].transform
    assert (cam.translation.x, cam.translation.y, cam.translation.z) == (0.5, 0.0, 1.2)
    assert (cam.rotation.x, cam.rotation.y, cam.rotation.z, cam.rotation.w) == (0.0, HALF_SQRT2, 0.0, HALF_SQRT2)
    for i, (t, tf) in enumerate(messages["/tf"]):
        (x,) = tf.transforms
        assert stamp_ns(x.header) == t - STAMP_LAG_NS
        assert (x.header.frame_id, x.child_frame_id, x.transform.translation.y) == ("base_link", "tool0", 0.01 * i)

    # string, wrench, joint state
    assert messages["/annotations"][0][1].data == "scoop: approach ✓"
    (t_w, wrench), = messages["/ft_sensor/wrench"]
    assert stamp_ns(wrench.header) == t_w - STAMP_LAG_NS and wrench.header.frame_id == "ft_sensor"
    f, tq = wrench.wrench.force, wrench.wrench.torque
    assert (f.x, f.y, f.z, tq.x, tq.y, tq.z) == (1.5, -2.0, 9.81, 0.1, 0.2, -0.3)
    (t_j, joints), = messages["/joint_states"]
    assert stamp_ns(joints.header) == t_j - STAMP_LAG_NS
    assert list(joints.name) == list(JOINTS)
    np.testing.assert_array_equal(joints.position, [0.1, -0.5, 1.0])
    np.testing.assert_array_equal(joints.velocity, [0.0, 0.0, 0.0])
    assert len(joints.effort) == 0

    # latching / QoS
    if fmt == "ros1":
        ext_static, ext_tf = connections["/tf_static"].ext, connections["/tf"].ext
        assert isinstance(ext_static, ConnectionExtRosbag1) and isinstance(ext_tf, ConnectionExtRosbag1)
        assert ext_static.latching == 1
        assert ext_tf.latching == 0
        assert connections["/tf"].digest == TF_MD5_ROS1
        # ROS1 header seq counts messages per topic
        assert [m.header.seq for _, m in messages["/camera/color/image_raw"]] == list(range(N_RGB))
    else:
        ext_static, ext_tf = connections["/tf_static"].ext, connections["/tf"].ext
        assert isinstance(ext_static, ConnectionExtRosbag2) and isinstance(ext_tf, ConnectionExtRosbag2)
        (qos,) = ext_static.offered_qos_profiles
        assert qos.durability == QosDurability.TRANSIENT_LOCAL
        assert all(q.durability != QosDurability.TRANSIENT_LOCAL for q in ext_tf.offered_qos_profiles)
        assert connections["/tf"].digest.startswith("RIHS01_")


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_other_encodings_and_noncontiguous_input(tmp_path: Path, fmt: BagFormat) -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    mono = rng.integers(0, 256, size=(6, 8), dtype=np.uint8)
    depth_m = rng.uniform(0.2, 3.0, size=(6, 8)).astype(np.float32)
    cases = [
        ("bgr8", rgb[:, ::-1], np.uint8, 3),  # a non-contiguous view must be written as its logical content
        ("mono8", mono.T.copy().T, np.uint8, 1),  # Fortran order
        ("32FC1", depth_m, np.float32, 1),
        ("16UC1", (depth_m * 1000).astype(">u2"), np.uint16, 1),  # big-endian input is written little-endian
    ]
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        for i, (encoding, image, _, _) in enumerate(cases):
            bag.write_image(f"/img/{i}", log_ns=i, stamp_ns=i, frame_id="cam", image=image, encoding=encoding)
    _, messages = read_bag(path)
    for i, (encoding, image, dtype, channels) in enumerate(cases):
        (_, msg), = messages[f"/img/{i}"]
        assert msg.encoding == encoding
        assert msg.step == image.shape[1] * channels * np.dtype(dtype).itemsize
        np.testing.assert_array_equal(image_array(msg, dtype, channels), image)


@pytest.mark.parametrize("fmt", FORMATS)
def test_existing_path_needs_overwrite(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_string("/annotations", log_ns=1, text="old")

    with pytest.raises(BagExistsError) as excinfo:
        BagWriter(path, fmt)
    message = str(excinfo.value)
    assert "\n" not in message and str(path) in message and "pass --overwrite" in message
    assert isinstance(excinfo.value, FileExistsError)

    with BagWriter(path, fmt, overwrite=True) as bag:
        bag.write_string("/annotations", log_ns=2, text="new")
    assert no_partials(tmp_path)
    _, messages = read_bag(path)
    assert [(t, m.data) for t, m in messages["/annotations"]] == [(2, "new")]


def test_overwrite_replaces_other_kind(tmp_path: Path) -> None:
    """A ROS2 bag folder may replace a plain file of the same name, and a ROS1 file a folder."""
    folder_target = tmp_path / "demo"
    folder_target.write_text("not a bag")
    with BagWriter(folder_target, "mcap", overwrite=True) as bag:
        bag.write_string("/a", log_ns=1, text="x")
    assert (folder_target / "metadata.yaml").is_file()

    file_target = tmp_path / "demo.bag"
    file_target.mkdir()
    (file_target / "junk").write_text("junk")
    with BagWriter(file_target, "ros1", overwrite=True) as bag:
        bag.write_string("/a", log_ns=1, text="y")
    assert file_target.is_file()
    assert no_partials(tmp_path)


class Boom(RuntimeError):
    pass


@pytest.mark.parametrize("exc_type", [Boom, KeyboardInterrupt])
@pytest.mark.parametrize("fmt", FORMATS)
def test_exception_leaves_nothing(tmp_path: Path, fmt: BagFormat, exc_type: type[BaseException]) -> None:
    path = bag_path(tmp_path, fmt)
    with pytest.raises(exc_type), BagWriter(path, fmt) as bag:
        write_demo(bag)
        assert not no_partials(tmp_path)  # the temporary sibling exists while writing
        assert not path.exists()
        raise exc_type("interrupted")
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt", FORMATS)
def test_exception_with_overwrite_keeps_old_bag(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_string("/annotations", log_ns=1, text="old")

    with pytest.raises(Boom), BagWriter(path, fmt, overwrite=True) as bag:
        write_demo(bag)
        raise Boom("crash while recording")

    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    connections, messages = read_bag(path)
    assert list(connections) == ["/annotations"]
    assert [(t, m.data) for t, m in messages["/annotations"]] == [(1, "old")]


def test_bad_input_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "demo.bag"
    with pytest.raises(ValueError, match="unknown bag format"):
        BagWriter(path, "rosbag3")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unit quaternion"):
        Transform(0, "a", "b", (0, 0, 0), (0, 0, 0, 2))
    with BagWriter(path, "ros1") as bag:
        with pytest.raises(ValueError, match="dtype"):
            bag.write_image("/i", log_ns=0, stamp_ns=0, frame_id="c", image=np.zeros((2, 2)), encoding="16UC1")
        with pytest.raises(ValueError, match="shape"):
            bag.write_image("/i", log_ns=0, stamp_ns=0, frame_id="c", image=np.zeros((2, 2), np.uint8), encoding="rgb8")
        with pytest.raises(ValueError, match="encoding"):
            bag.write_image("/i", log_ns=0, stamp_ns=0, frame_id="c", image=np.zeros((2, 2), np.uint8), encoding="yuv")
        with pytest.raises(ValueError, match="3x3"):
            bag.write_camera_info("/ci", log_ns=0, stamp_ns=0, frame_id="c", width=2, height=2, K=np.eye(4))
        with pytest.raises(ValueError, match="names"):
            bag.write_joint_state("/js", log_ns=0, stamp_ns=0, names=["a"], position=[1, 2], velocity=[], effort=[])
        bag.write_string("/s", log_ns=10, text="a")
        with pytest.raises(ValueError, match="backwards"):
            bag.write_string("/s", log_ns=9, text="b")
        with pytest.raises(ValueError, match="carries"):
            bag.write_wrench("/s", log_ns=11, stamp_ns=11, frame_id="f", force=[0, 0, 0], torque=[0, 0, 0])
    _, messages = read_bag(path)
    assert list(messages) == ["/s"]
    with pytest.raises(RuntimeError, match="not open"):
        BagWriter(tmp_path / "other.bag", "ros1").write_string("/s", log_ns=0, text="x")
    other = BagWriter(tmp_path / "other.bag", "ros1")
    with other:
        pass
    with pytest.raises(RuntimeError, match="writes one bag"), other:
        pass
    with pytest.raises(RuntimeError, match="not open"):
        other.write_string("/s", log_ns=1, text="after close")
