"""Tests of :mod:`oneshot_lerobot.bags.decoders` on messages read back from real bags.

Every message here goes through a real bag (BagWriter, or rosbags' own writers for what BagWriter does not
write: padded rows, big-endian pixels, other encodings, compressed images, other message types) and is read
back with :func:`oneshot_lerobot.bags.reader.open_bag`, so the decoders see exactly what rosbags hands a
converter, for ROS1 and ROS2 alike.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from oneshot_lerobot.bags.decoders import (
    NO_DEPTH,
    CameraIntrinsics,
    DecodeError,
    decode_camera_info,
    decode_depth_mm,
    decode_rgb,
    decode_string,
    flatten,
    header_stamp_ns,
    joint_values,
)
from oneshot_lerobot.bags.reader import deserialize, opened_bag
from oneshot_lerobot.bags.tf import TfBuffer
from oneshot_lerobot.bags.writer import BagFormat, BagWriter, Transform
from tests.conftest import SHARED_FIXTURES

FORMATS: tuple[BagFormat, ...] = ("ros1", "mcap", "sqlite3")
ROS2_FORMATS: tuple[BagFormat, ...] = ("mcap", "sqlite3")
T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 10_000_000
NS_PER_S = 1_000_000_000
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"
H, W = 5, 7
PAD = 9  # bytes of row padding: step = W * bpp + PAD
JPEG_MAX_MEAN_ERROR = 3.0  # grey levels, quality 100 on a smooth image
CDR_TEST_SQLITE = SHARED_FIXTURES / "bags" / "rosbag2_cdr_test_sqlite3"
HUMAN_POSE = SHARED_FIXTURES / "bags" / "human_pose_demo_ros1.bag"
K = np.array([[615.5, 0.0, 320.25], [0.0, 616.0, 240.75], [0.0, 0.0, 1.0]])
D = (0.11, -0.22, 0.001, -0.002, 0.033)


# ---------------------------------------------------------------------------------------------- bag helpers


def bag_path(tmp_path: Path, fmt: BagFormat, stem: str = "bag") -> Path:
    return tmp_path / (f"{stem}.bag" if fmt == "ros1" else stem)


def typestore(fmt: BagFormat) -> Typestore:
    if fmt != "ros1":
        return get_typestore(Stores.ROS2_HUMBLE)
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    return store


def write_raw_bag(path: Path, fmt: BagFormat, store: Typestore, records: Sequence[tuple[str, str, Any]]) -> None:
    """Write ``(topic, msgtype, message)`` records with rosbags' writers, one every ``PERIOD_NS``."""
    if fmt == "ros1":
        writer: Rosbag1Writer | Rosbag2Writer = Rosbag1Writer(path)
        serialize = store.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Rosbag2Writer(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        connections: dict[str, Any] = {}
        for i, (topic, msgtype, msg) in enumerate(records):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], T0_NS + i * PERIOD_NS, serialize(msg, msgtype))


def read_bag(path: Path) -> list[tuple[str, str, Any]]:
    """Every message of a bag as ``(topic, msgtype, message)``, in log-time order."""
    with opened_bag(path) as reader:
        return [(c.topic, c.msgtype, deserialize(reader, c, raw)) for c, _t, raw in reader.messages()]


def round_trip(tmp_path: Path, fmt: BagFormat, build: Any) -> list[tuple[str, str, Any]]:
    """Build records with ``build(store, ros1)``, write them into a bag, read them back."""
    store = typestore(fmt)
    path = bag_path(tmp_path, fmt)
    write_raw_bag(path, fmt, store, build(store, fmt == "ros1"))
    return read_bag(path)


def only(messages: list[tuple[str, str, Any]], topic: str) -> list[Any]:
    return [msg for t, _type, msg in messages if t == topic]


# ---------------------------------------------------------------------------------------------- message builders


def make_header(store: Typestore, ros1: bool, stamp_ns: int, frame_id: str = "frame") -> Any:
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    if ros1:
        return store.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def make_image(
    store: Typestore,
    ros1: bool,
    pixels: np.ndarray,
    encoding: str,
    *,
    pad: int = 0,
    big_endian: bool = False,
) -> Any:
    """An Image of ``pixels`` ((H, W) or (H, W, C)), rows padded by ``pad`` bytes of 0xAB garbage."""
    height, width = pixels.shape[:2]
    dtype = pixels.dtype.newbyteorder(">" if big_endian else "<")
    rows = np.ascontiguousarray(pixels, dtype=dtype).reshape(height, -1).view(np.uint8)
    padded = np.full((height, rows.shape[1] + pad), 0xAB, dtype=np.uint8)
    padded[:, : rows.shape[1]] = rows
    return store.types[IMAGE](
        header=make_header(store, ros1, T0_NS, "camera"),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(big_endian),
        step=padded.shape[1],
        data=padded.reshape(-1),
    )


def make_compressed(store: Typestore, ros1: bool, fmt: str, data: bytes) -> Any:
    return store.types[COMPRESSED](
        header=make_header(store, ros1, T0_NS, "camera"), format=fmt, data=np.frombuffer(data, dtype=np.uint8)
    )


def vec3(store: Typestore, xyz: Sequence[float]) -> Any:
    return store.types["geometry_msgs/msg/Vector3"](*map(float, xyz))


def quat(store: Typestore, xyzw: Sequence[float]) -> Any:
    return store.types["geometry_msgs/msg/Quaternion"](*map(float, xyzw))


def point(store: Typestore, xyz: Sequence[float]) -> Any:
    return store.types["geometry_msgs/msg/Point"](*map(float, xyz))


def pose(store: Typestore, xyz: Sequence[float], xyzw: Sequence[float]) -> Any:
    return store.types["geometry_msgs/msg/Pose"](position=point(store, xyz), orientation=quat(store, xyzw))


def rgb_pixels() -> np.ndarray:
    return ((np.arange(H * W * 3).reshape(H, W, 3) * 37 + 11) % 256).astype(np.uint8)


def smooth_rgb(height: int = 32, width: int = 48) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width]
    return np.stack([x * 5, y * 7, (x + y) * 2], axis=-1).astype(np.uint8)


# ---------------------------------------------------------------------------------------------- stamps


@pytest.mark.parametrize("fmt", FORMATS)
def test_header_stamp(tmp_path: Path, fmt: BagFormat) -> None:
    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        stamped = store.types["geometry_msgs/msg/PoseStamped"](
            header=make_header(store, ros1, T0_NS + 123_456_789), pose=pose(store, (1, 2, 3), (0, 0, 0, 1))
        )
        unstamped = store.types["geometry_msgs/msg/PoseStamped"](
            header=make_header(store, ros1, 0), pose=pose(store, (1, 2, 3), (0, 0, 0, 1))
        )
        return [
            ("/stamped", "geometry_msgs/msg/PoseStamped", stamped),
            ("/zero", "geometry_msgs/msg/PoseStamped", unstamped),
            ("/bare", "geometry_msgs/msg/Pose", pose(store, (1, 2, 3), (0, 0, 0, 1))),
        ]

    messages = round_trip(tmp_path, fmt, build)
    assert header_stamp_ns(only(messages, "/stamped")[0]) == T0_NS + 123_456_789
    assert header_stamp_ns(only(messages, "/zero")[0]) is None  # an unset stamp is no stamp
    assert header_stamp_ns(only(messages, "/bare")[0]) is None


# ---------------------------------------------------------------------------------------------- rgb


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_rgb_from_bagwriter_images(tmp_path: Path, fmt: BagFormat, encoding: str) -> None:
    rgb = rgb_pixels()
    image = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb[..., 1]}[encoding]
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_image("/cam", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="cam", image=image, encoding=encoding)
    [(_topic, msgtype, msg)] = read_bag(path)
    out = decode_rgb(msg, msgtype)
    expected = np.repeat(rgb[..., 1:2], 3, axis=2) if encoding == "mono8" else rgb
    assert out.dtype == np.uint8 and out.shape == (H, W, 3) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, expected)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_rgb_encodings_with_row_padding(tmp_path: Path, fmt: BagFormat) -> None:
    rgb = rgb_pixels()
    alpha = np.full((H, W, 1), 200, dtype=np.uint8)
    sources = {
        "rgb8": rgb,
        "bgr8": rgb[..., ::-1],
        "rgba8": np.concatenate([rgb, alpha], axis=2),
        "bgra8": np.concatenate([rgb[..., ::-1], alpha], axis=2),
        "mono8": rgb[..., 0],
    }

    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        return [(f"/cam/{enc}", IMAGE, make_image(store, ros1, px, enc, pad=PAD)) for enc, px in sources.items()]

    messages = round_trip(tmp_path, fmt, build)
    for encoding in sources:
        [msg] = only(messages, f"/cam/{encoding}")
        assert msg.step > msg.width * (msg.data.size // msg.height // msg.width)  # really padded
        out = decode_rgb(msg, IMAGE, topic=f"/cam/{encoding}")
        expected = np.repeat(rgb[..., :1], 3, axis=2) if encoding == "mono8" else rgb
        np.testing.assert_array_equal(out, expected, err_msg=encoding)
        assert out.flags.c_contiguous and out.flags.writeable


def test_rgb_errors(tmp_path: Path) -> None:
    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        good = make_image(store, ros1, rgb_pixels(), "rgb8")
        yuv = make_image(store, ros1, rgb_pixels()[..., :2], "yuv422")
        short_step = make_image(store, ros1, rgb_pixels(), "rgb8")
        short_step.step = W * 3 - 1
        truncated = make_image(store, ros1, rgb_pixels(), "rgb8")
        truncated.data = truncated.data[:-1]
        return [("/good", IMAGE, good), ("/yuv", IMAGE, yuv), ("/step", IMAGE, short_step), ("/cut", IMAGE, truncated)]

    messages = round_trip(tmp_path, "mcap", build)
    with pytest.raises(DecodeError) as info:
        decode_rgb(only(messages, "/yuv")[0], IMAGE, topic="/camera/x")
    assert str(info.value).startswith(
        "unsupported image encoding 'yuv422' on /camera/x: supported: rgb8, bgr8, rgba8, bgra8, mono8"
    )
    with pytest.raises(DecodeError, match="step 20 is shorter than a row of 7 pixels of 3 bytes"):
        decode_rgb(only(messages, "/step")[0], IMAGE)
    with pytest.raises(DecodeError, match="image data has 104 bytes, 5 rows of step 21 need 105 on /c"):
        decode_rgb(only(messages, "/cut")[0], IMAGE, topic="/c")
    empty = only(messages, "/good")[0]
    empty.height, empty.width, empty.step = 0, 0, 0
    assert decode_rgb(empty, IMAGE).shape == (0, 0, 3)
    with pytest.raises(DecodeError, match="cannot decode sensor_msgs/msg/CameraInfo on /i as an RGB image"):
        decode_rgb(only(messages, "/good")[0], "sensor_msgs/msg/CameraInfo", topic="/i")


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_compressed_rgb_jpeg_and_png(tmp_path: Path, fmt: BagFormat) -> None:
    rgb = smooth_rgb()
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 100])[1].tobytes()
    png = cv2.imencode(".png", bgr)[1].tobytes()
    grey_png = cv2.imencode(".png", rgb[..., 0])[1].tobytes()

    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        return [
            ("/jpeg", COMPRESSED, make_compressed(store, ros1, "rgb8; jpeg compressed bgr8", jpeg)),
            ("/png", COMPRESSED, make_compressed(store, ros1, "png", png)),
            ("/grey", COMPRESSED, make_compressed(store, ros1, "", grey_png)),  # format left empty
            ("/garbage", COMPRESSED, make_compressed(store, ros1, "yuv", b"\x00\x01\x02\x03" * 10)),
            ("/broken", COMPRESSED, make_compressed(store, ros1, "jpeg", jpeg[:4] + b"\x00" * 50)),
            ("/depth", COMPRESSED, make_compressed(store, ros1, "16UC1; compressedDepth png", png)),
        ]

    messages = round_trip(tmp_path, fmt, build)
    out = decode_rgb(only(messages, "/jpeg")[0], COMPRESSED)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert np.abs(out.astype(float) - rgb).mean() < JPEG_MAX_MEAN_ERROR
    np.testing.assert_array_equal(decode_rgb(only(messages, "/png")[0], COMPRESSED), rgb)
    np.testing.assert_array_equal(decode_rgb(only(messages, "/grey")[0], COMPRESSED), np.repeat(rgb[..., :1], 3, 2))
    with pytest.raises(DecodeError, match="unsupported CompressedImage format 'yuv' on /g: supported: jpeg, png"):
        decode_rgb(only(messages, "/garbage")[0], COMPRESSED, topic="/g")
    with pytest.raises(DecodeError, match="cannot decode CompressedImage .'jpeg'.: the image data is corrupt"):
        decode_rgb(only(messages, "/broken")[0], COMPRESSED)
    with pytest.raises(DecodeError, match="is a compressed depth image"):
        decode_rgb(only(messages, "/depth")[0], COMPRESSED)


# ---------------------------------------------------------------------------------------------- depth


def depth_mm_pixels() -> np.ndarray:
    return (np.arange(H * W).reshape(H, W) * 997 + 300).astype(np.uint16)  # > 255: byte order matters


@pytest.mark.parametrize("fmt", FORMATS)
def test_depth_16uc1_and_32fc1_from_bagwriter(tmp_path: Path, fmt: BagFormat) -> None:
    mm = depth_mm_pixels()
    metres = mm.astype(np.float32) / 1000
    special = np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 0.0004, 1.2346, 65.535, 65.6], dtype=np.float32)
    metres.reshape(-1)[: special.size] = special
    expected_special = [0, 0, 0, 0, 0, 0, 1235, 65535, 0]
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_image("/d16", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="d", image=mm, encoding="16UC1")
        bag.write_image("/d32", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="d", image=metres, encoding="32FC1")
    messages = read_bag(path)
    out16 = decode_depth_mm(only(messages, "/d16")[0], IMAGE)
    assert out16.dtype == np.uint16 and out16.shape == (H, W)
    np.testing.assert_array_equal(out16, mm)
    out32 = decode_depth_mm(only(messages, "/d32")[0], IMAGE)
    assert out32.dtype == np.uint16
    assert out32.reshape(-1)[: special.size].tolist() == expected_special
    np.testing.assert_array_equal(out32.reshape(-1)[special.size :], mm.reshape(-1)[special.size :])


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_depth_padding_and_big_endian(tmp_path: Path, fmt: BagFormat) -> None:
    mm = depth_mm_pixels()
    metres = mm.astype(np.float32) / 1000
    metres[0, 0] = np.nan

    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        return [
            ("/mono16", IMAGE, make_image(store, ros1, mm, "mono16", pad=PAD)),  # odd padding: unaligned rows
            ("/be16", IMAGE, make_image(store, ros1, mm, "16UC1", pad=PAD, big_endian=True)),
            ("/be32", IMAGE, make_image(store, ros1, metres, "32FC1", pad=PAD, big_endian=True)),
            ("/rgb", IMAGE, make_image(store, ros1, rgb_pixels(), "rgb8")),
        ]

    messages = round_trip(tmp_path, fmt, build)
    np.testing.assert_array_equal(decode_depth_mm(only(messages, "/mono16")[0], IMAGE), mm)
    np.testing.assert_array_equal(decode_depth_mm(only(messages, "/be16")[0], IMAGE), mm)
    expected = mm.copy()
    expected[0, 0] = NO_DEPTH
    np.testing.assert_array_equal(decode_depth_mm(only(messages, "/be32")[0], IMAGE), expected)
    with pytest.raises(DecodeError) as info:
        decode_depth_mm(only(messages, "/rgb")[0], IMAGE, topic="/rgb")
    assert str(info.value).startswith("unsupported depth encoding 'rgb8' on /rgb: supported: 16UC1, mono16, 32FC1")


def compressed_depth_header(fmt: int, quant_a: float, quant_b: float) -> bytes:
    return np.array([(fmt, quant_a, quant_b)], dtype=[("f", "<i4"), ("a", "<f4"), ("b", "<f4")]).tobytes()


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_compressed_depth(tmp_path: Path, fmt: BagFormat) -> None:
    mm = depth_mm_pixels()
    png16 = cv2.imencode(".png", mm)[1].tobytes()
    png8 = cv2.imencode(".png", (mm % 256).astype(np.uint8))[1].tobytes()
    jpeg = cv2.imencode(".jpg", (mm % 256).astype(np.uint8))[1].tobytes()
    # compressedDepth 32FC1 stores quantized inverse depth: inv = A / depth + B, depth = A / (inv - B)
    quant_a, quant_b = 2000.0, -1.0
    depth_m = np.array([[0.5, 2.0, 4.0, 0.0]], dtype=np.float32)  # the last one: no reading
    inverse = np.zeros(depth_m.shape, dtype=np.uint16)
    valid = depth_m > 0
    inverse[valid] = np.rint(quant_a / depth_m[valid] + quant_b).astype(np.uint16)
    inverse_png = cv2.imencode(".png", inverse)[1].tobytes()

    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        header16 = compressed_depth_header(0, 0.0, 0.0)
        header32 = compressed_depth_header(0, quant_a, quant_b)
        return [
            ("/png", COMPRESSED, make_compressed(store, ros1, "16UC1; png compressed", png16)),
            ("/cd16", COMPRESSED, make_compressed(store, ros1, "16UC1; compressedDepth png", header16 + png16)),
            ("/cd32", COMPRESSED, make_compressed(store, ros1, "32FC1; compressedDepth png", header32 + inverse_png)),
            ("/cd16_bare", COMPRESSED, make_compressed(store, ros1, "16UC1; compressedDepth", png16)),
            ("/png8", COMPRESSED, make_compressed(store, ros1, "png", png8)),
            ("/jpeg", COMPRESSED, make_compressed(store, ros1, "jpeg", jpeg)),
            ("/short", COMPRESSED, make_compressed(store, ros1, "16UC1; compressedDepth png", b"\x00" * 5)),
        ]

    messages = round_trip(tmp_path, fmt, build)
    for topic in ("/png", "/cd16", "/cd16_bare"):
        out = decode_depth_mm(only(messages, topic)[0], COMPRESSED)
        assert out.dtype == np.uint16
        np.testing.assert_array_equal(out, mm, err_msg=topic)
    assert decode_depth_mm(only(messages, "/cd32")[0], COMPRESSED).tolist() == [[500, 2000, 4000, 0]]
    with pytest.raises(DecodeError, match="expected a single-channel 16-bit png"):
        decode_depth_mm(only(messages, "/png8")[0], COMPRESSED)
    with pytest.raises(DecodeError, match="unsupported depth CompressedImage format 'jpeg' on /j: supported: 16-bit"):
        decode_depth_mm(only(messages, "/jpeg")[0], COMPRESSED, topic="/j")
    with pytest.raises(DecodeError, match="shorter than its header"):
        decode_depth_mm(only(messages, "/short")[0], COMPRESSED)


# ---------------------------------------------------------------------------------------------- camera info


@pytest.mark.parametrize("fmt", FORMATS)
def test_camera_info_ros1_and_ros2(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_camera_info(
            "/info", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="camera_optical", width=640, height=480, K=K, D=D
        )
    [(_topic, _msgtype, msg)] = read_bag(path)
    assert hasattr(msg, "K") == (fmt == "ros1")  # the field spelling really differs
    info = decode_camera_info(msg)
    assert isinstance(info, CameraIntrinsics)
    assert (info.width, info.height, info.distortion_model, info.frame_id) == (640, 480, "plumb_bob", "camera_optical")
    assert info.K.shape == (3, 3) and info.K.dtype == np.float64
    np.testing.assert_array_equal(info.K, K)
    np.testing.assert_array_equal(info.D, D)
    assert info.calibrated
    as_json = json.loads(json.dumps(info.to_dict()))
    assert as_json["K"] == K.tolist() and as_json["D"] == list(D) and as_json["width"] == 640


def test_camera_info_errors(tmp_path: Path) -> None:
    messages = read_bag(CDR_TEST_SQLITE)
    with pytest.raises(DecodeError, match="has no field 'k' or 'K': expected a sensor_msgs/CameraInfo"):
        decode_camera_info(messages[0][2])


# ---------------------------------------------------------------------------------------------- flatten


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_flatten_standard_types(tmp_path: Path, fmt: BagFormat) -> None:
    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        t = store.types
        hdr = make_header(store, ros1, T0_NS, "base")
        layout = t["std_msgs/msg/MultiArrayLayout"](
            dim=[t["std_msgs/msg/MultiArrayDimension"](label="x", size=3, stride=3)], data_offset=0
        )
        transform = t["geometry_msgs/msg/Transform"](
            translation=vec3(store, (0.1, 0.2, 0.3)), rotation=quat(store, (0, 0, 0.6, 0.8))
        )
        twist = t["geometry_msgs/msg/Twist"](linear=vec3(store, (1, 2, 3)), angular=vec3(store, (4, 5, 6)))
        return [
            ("/f64", "std_msgs/msg/Float64", t["std_msgs/msg/Float64"](data=2.5)),
            ("/i32", "std_msgs/msg/Int32", t["std_msgs/msg/Int32"](data=-7)),
            ("/bool", "std_msgs/msg/Bool", t["std_msgs/msg/Bool"](data=True)),
            ("/multi", "std_msgs/msg/Float64MultiArray",
             t["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array([1.5, -2.5, 3.5]))),
            ("/pose_stamped", "geometry_msgs/msg/PoseStamped",
             t["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose(store, (1, 2, 3), (0, 0, 0.6, 0.8)))),
            ("/tf_stamped", "geometry_msgs/msg/TransformStamped",
             t["geometry_msgs/msg/TransformStamped"](header=hdr, child_frame_id="tool", transform=transform)),
            ("/twist", "geometry_msgs/msg/TwistStamped", t["geometry_msgs/msg/TwistStamped"](header=hdr, twist=twist)),
            ("/pose", "geometry_msgs/msg/Pose", pose(store, (4, 5, 6), (1, 0, 0, 0))),
            ("/text", "std_msgs/msg/String", t["std_msgs/msg/String"](data="hello")),
        ]

    messages = round_trip(tmp_path, fmt, build)

    def check(topic: str, path: str, values: Sequence[float], names: Sequence[str]) -> None:
        got_values, got_names = flatten(only(messages, topic)[0], path)
        assert got_values.dtype == np.float64
        np.testing.assert_allclose(got_values, values, err_msg=f"{topic} {path}")
        assert got_names == tuple(names)
        assert not any("/" in name for name in got_names)

    xyz, xyzw = ("x", "y", "z"), ("x", "y", "z", "w")
    check("/f64", "data", [2.5], ["data"])
    check("/i32", "data", [-7], ["data"])
    check("/bool", "data", [1.0], ["data"])
    check("/multi", "data", [1.5, -2.5, 3.5], ["data.0", "data.1", "data.2"])
    check("/pose_stamped", "pose", [1, 2, 3, 0, 0, 0.6, 0.8],
          [f"position.{a}" for a in xyz] + [f"orientation.{a}" for a in xyzw])
    check("/pose_stamped", "pose.orientation", [0, 0, 0.6, 0.8], xyzw)
    check("/pose_stamped", "pose.position.z", [3], ["z"])
    check("/tf_stamped", "transform", [0.1, 0.2, 0.3, 0, 0, 0.6, 0.8],
          [f"translation.{a}" for a in xyz] + [f"rotation.{a}" for a in xyzw])
    check("/twist", "twist", [1, 2, 3, 4, 5, 6], [f"linear.{a}" for a in xyz] + [f"angular.{a}" for a in xyz])
    check("/pose", "", [4, 5, 6, 1, 0, 0, 0], [f"position.{a}" for a in xyz] + [f"orientation.{a}" for a in xyzw])
    # the whole stamped message: the header (with ROS1's seq) and the child frame string are skipped
    check("/tf_stamped", "", [0.1, 0.2, 0.3, 0, 0, 0.6, 0.8],
          [f"transform.translation.{a}" for a in xyz] + [f"transform.rotation.{a}" for a in xyzw])
    # the layout's dimension sizes are numbers too: the whole Float64MultiArray keeps them, in field order
    check("/multi", "", [3, 3, 0, 1.5, -2.5, 3.5],
          ["layout.dim.0.size", "layout.dim.0.stride", "layout.data_offset", "data.0", "data.1", "data.2"])

    with pytest.raises(DecodeError) as info:
        flatten(only(messages, "/pose_stamped")[0], "pose.positon")
    assert str(info.value) == (
        "no field 'positon' at 'pose.positon' in geometry_msgs/msg/PoseStamped: "
        "geometry_msgs/msg/Pose has fields position, orientation"
    )
    with pytest.raises(DecodeError, match=r"no field 'wrench' at 'wrench' in .*has fields header, pose"):
        flatten(only(messages, "/pose_stamped")[0], "wrench")
    with pytest.raises(DecodeError, match="cannot go into 'x' at 'data.x'"):
        flatten(only(messages, "/f64")[0], "data.x")
    with pytest.raises(DecodeError, match="index 3 at 'data.3' .* out of range: the sequence has 3 items"):
        flatten(only(messages, "/multi")[0], "data.3")
    with pytest.raises(DecodeError, match="nothing numeric in std_msgs/msg/String"):
        flatten(only(messages, "/text")[0])
    for skipped in ("header", "header.stamp"):  # explicitly selected stamps are skipped too (ROS1's seq also)
        with pytest.raises(DecodeError, match=f"nothing numeric in field '{skipped}' of geometry_msgs/msg/PoseStamped"):
            flatten(only(messages, "/pose_stamped")[0], skipped)
    with pytest.raises(DecodeError, match="has fields header, child_frame_id, transform"):
        flatten(only(messages, "/tf_stamped")[0], "child")
    check("/multi", "data.1", [-2.5], ["1"])


@pytest.mark.parametrize("fmt", FORMATS)
def test_flatten_wrench_from_bagwriter(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_wrench("/ft", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="ft", force=(1, -2, 3), torque=(0.1, 0.2, -0.3))
    [(_topic, _msgtype, msg)] = read_bag(path)
    values, names = flatten(msg, "wrench")
    np.testing.assert_allclose(values, [1, -2, 3, 0.1, 0.2, -0.3])
    assert names == ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")
    assert flatten(msg, "")[1][0] == "wrench.force.x"


def test_flatten_custom_types_from_the_fixture() -> None:
    messages = read_bag(CDR_TEST_SQLITE)
    basic = only(messages, "/test_topic")[0]
    values, names = flatten(basic)
    assert names == (
        "bool_value", "byte_value", "char_value", "float32_value", "float64_value", "int8_value", "uint8_value",
        "int16_value", "uint16_value", "int32_value", "uint32_value", "int64_value", "uint64_value",
    )
    assert values[names.index("int32_value")] == 123 and values.sum() == 123

    arrays = only(messages, "/array_topic")[0]
    values, names = flatten(arrays)
    n_numeric_arrays = 13  # every basic type but string, 3 elements each, twice (plain and *_default)
    n_nested = 2 * 3 * 13  # BasicTypes[3] and Defaults[3]; Constants has no fields, strings are skipped
    assert len(names) == len(values) == 2 * n_numeric_arrays * 3 + n_nested + 1
    assert len(set(names)) == len(names) and not any("/" in n for n in names)
    assert names[:3] == ("bool_values.0", "bool_values.1", "bool_values.2")
    assert names[-1] == "alignment_check"
    assert not any(n.startswith(("string_values", "constants_values")) for n in names)
    assert values[names.index("defaults_values.2.int32_value")] == -30000
    assert values[names.index("basic_types_values.1.float64_value")] == 0.0
    np.testing.assert_array_equal(values[:3], [1, 0, 1])

    values, names = flatten(arrays, "float64_values_default")
    np.testing.assert_allclose(values, [3.1415, 0.0, -3.1415])
    assert names == ("float64_values_default.0", "float64_values_default.1", "float64_values_default.2")
    values, names = flatten(arrays, "defaults_values.1")
    assert names[0] == "bool_value" and len(names) == 13
    with pytest.raises(DecodeError, match="nothing numeric in field 'string_values'"):
        flatten(arrays, "string_values")
    with pytest.raises(DecodeError, match="nothing numeric in field 'constants_values'"):
        flatten(arrays, "constants_values")


def test_flatten_human_pose_fixture() -> None:
    with opened_bag(HUMAN_POSE) as reader:
        conn, _log_ns, raw = next(iter(reader.messages()))
        msg = deserialize(reader, conn, raw)
    values, names = flatten(msg)
    assert names == ("position.x", "position.y", "position.z", "orientation.x", "orientation.y", "orientation.z",
                     "orientation.w")
    assert abs(np.linalg.norm(values[3:]) - 1.0) < 1e-3
    assert header_stamp_ns(msg) is None


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_decode_string(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_string("/note", log_ns=T0_NS, text="pour now ✓")
        bag.write_wrench("/ft", log_ns=T0_NS, stamp_ns=T0_NS, frame_id="ft", force=(1, 2, 3), torque=(4, 5, 6))
    messages = read_bag(path)
    assert decode_string(only(messages, "/note")[0]) == "pour now ✓"
    assert decode_string(only(messages, "/ft")[0], "header.frame_id") == "ft"
    with pytest.raises(DecodeError, match="field 'wrench' of geometry_msgs/msg/WrenchStamped is not a string"):
        decode_string(only(messages, "/ft")[0], "wrench")
    with pytest.raises(DecodeError, match="no field 'data'"):
        decode_string(only(messages, "/ft")[0])


# ---------------------------------------------------------------------------------------------- joints


@pytest.mark.parametrize("fmt", FORMATS)
def test_joint_values_merge_by_name(tmp_path: Path, fmt: BagFormat) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_joint_state("/js", log_ns=T0_NS, stamp_ns=T0_NS, names=["a", "b", "c"],
                              position=[1.0, 2.0, 3.0], velocity=[0.1, 0.2, 0.3], effort=[])
        bag.write_joint_state("/js", log_ns=T0_NS + 1, stamp_ns=T0_NS + 1, names=["c", "a", "b"],
                              position=[30.0, 10.0, 20.0], velocity=[], effort=[7.0, 8.0, 9.0])
        bag.write_joint_state("/js", log_ns=T0_NS + 2, stamp_ns=T0_NS + 2, names=["gripper", "b"],
                              position=[0.04, 200.0], velocity=[], effort=[])
    first, reordered, subset = only(read_bag(path), "/js")
    joints = ("a", "b", "c")
    np.testing.assert_array_equal(joint_values(first, joints), [1, 2, 3])
    np.testing.assert_array_equal(joint_values(reordered, joints), [10, 20, 30])
    np.testing.assert_array_equal(joint_values(reordered, ("b", "c")), [20, 30])
    np.testing.assert_array_equal(joint_values(reordered, joints, "effort"), [8, 9, 7])
    np.testing.assert_array_equal(joint_values(first, joints, "velocity"), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(joint_values(first, joints, "effort"), [np.nan] * 3)  # empty vector
    np.testing.assert_array_equal(joint_values(subset, ("a", "b", "gripper")), [np.nan, 200, 0.04])
    assert joint_values(first, joints).dtype == np.float64
    with pytest.raises(DecodeError, match="unknown JointState field 'torque': expected one of position"):
        joint_values(first, joints, "torque")


def test_joint_values_malformed(tmp_path: Path) -> None:
    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        msg = store.types["sensor_msgs/msg/JointState"](
            header=make_header(store, ros1, T0_NS), name=["a", "b"], position=np.array([1.0, 2.0, 3.0]),
            velocity=np.array([]), effort=np.array([]),
        )
        return [("/js", "sensor_msgs/msg/JointState", msg)]

    [(_topic, _type, msg)] = round_trip(tmp_path, "ros1", build)
    with pytest.raises(DecodeError, match="JointState has 2 names but 3 position values"):
        joint_values(msg, ("a",))


# ---------------------------------------------------------------------------------------------- tf


def matrix(translation: Sequence[float], xyzw: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(xyzw).as_matrix()
    out[:3, 3] = translation
    return out


def assert_pose(got: np.ndarray | None, expected: np.ndarray) -> None:
    assert got is not None and got.shape == (7,) and got.dtype == np.float64
    np.testing.assert_allclose(got[:3], expected[:3, 3], atol=1e-12)
    want_q = Rotation.from_matrix(expected[:3, :3]).as_quat()
    q = got[3:]
    assert abs(np.linalg.norm(q) - 1) < 1e-12
    assert min(np.abs(q - want_q).max(), np.abs(q + want_q).max()) < 1e-9  # q and -q are one rotation


def quat_from_euler(euler_xyz_deg: Sequence[float]) -> tuple[float, float, float, float]:
    return tuple(float(c) for c in Rotation.from_euler("xyz", euler_xyz_deg, degrees=True).as_quat())


@pytest.mark.parametrize("fmt", FORMATS)
def test_tf_chain_composition(tmp_path: Path, fmt: BagFormat) -> None:
    edges = {
        ("world", "base"): ((0.5, -0.2, 0.1), quat_from_euler((0, 0, 90))),
        ("base", "arm"): ((0.0, 0.3, 0.8), quat_from_euler((30, -10, 5))),
        ("arm", "tool"): ((0.1, 0.0, 0.25), quat_from_euler((-45, 60, 15))),
        ("world", "camera"): ((2.0, 1.0, 1.5), quat_from_euler((-120, 0, 45))),
    }
    t_arm_stamp, t_tool_stamp = T0_NS + 5_000_000, T0_NS + 2_000_000
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as bag:
        bag.write_tf("/tf_static", log_ns=T0_NS, transforms=[
            Transform(T0_NS - 10 * NS_PER_S, "world", "base", *edges[("world", "base")]),
            Transform(T0_NS - 10 * NS_PER_S, "/world", "camera", *edges[("world", "camera")]),  # ROS1-style slash
        ])
        bag.write_tf("/tf", log_ns=T0_NS + 1, transforms=[
            Transform(t_arm_stamp - 1_000_000, "base", "arm", (9.0, 9.0, 9.0), (0.0, 0.0, 0.0, 1.0)),
        ])
        bag.write_tf("/tf", log_ns=T0_NS + 2, transforms=[
            Transform(t_arm_stamp, "base", "arm", *edges[("base", "arm")]),
            Transform(t_tool_stamp, "arm", "tool", *edges[("arm", "tool")]),
        ])
        bag.write_tf("/tf", log_ns=T0_NS + 3, transforms=[  # older than what the buffer has: ignored
            Transform(t_arm_stamp - 2_000_000, "base", "arm", (7.0, 7.0, 7.0), (0.0, 0.0, 0.0, 1.0)),
        ])
    tf = TfBuffer()
    for topic, _msgtype, msg in read_bag(path):
        if topic == "/tf_static":
            assert TfBuffer.edges_in(msg) == {("world", "base"), ("world", "camera")}
        tf.add(msg, static=topic == "/tf_static")

    m = {key: matrix(*value) for key, value in edges.items()}
    world_tool = m[("world", "base")] @ m[("base", "arm")] @ m[("arm", "tool")]
    assert_pose(tf.lookup("world", "base"), m[("world", "base")])
    assert_pose(tf.lookup("world", "tool"), world_tool)
    assert_pose(tf.lookup("tool", "world"), np.linalg.inv(world_tool))
    assert_pose(tf.lookup("camera", "tool"), np.linalg.inv(m[("world", "camera")]) @ world_tool)
    assert_pose(tf.lookup("tool", "camera"), np.linalg.inv(world_tool) @ m[("world", "camera")])
    assert_pose(tf.lookup("arm", "base"), np.linalg.inv(m[("base", "arm")]))
    assert_pose(tf.lookup("/base", "tool"), m[("base", "arm")] @ m[("arm", "tool")])
    assert_pose(tf.lookup("tool", "tool"), np.eye(4))

    assert tf.stamp_of("world", "tool") == t_tool_stamp  # the oldest dynamic edge on the chain
    assert tf.stamp_of("camera", "arm") == t_arm_stamp
    static_stamp = T0_NS - 10 * NS_PER_S
    assert tf.stamp_of("world", "camera") == static_stamp and tf.is_static("world", "camera")  # never stale
    assert tf.stamp_of("camera", "base") == static_stamp and tf.is_static("camera", "base")
    assert tf.stamp_of("tool", "tool") is None and tf.is_static("tool", "tool")
    assert not tf.is_static("world", "tool")
    assert tf.lookup("world", "nowhere") is None and tf.stamp_of("world", "nowhere") is None
    assert not tf.is_static("world", "nowhere")
    assert tf.frames == {"world", "base", "arm", "tool", "camera"}


def test_tf_reparenting_and_rejected_transforms(tmp_path: Path) -> None:
    def build(store: Typestore, ros1: bool) -> list[tuple[str, str, Any]]:
        t = store.types

        def stamped(parent: str, child: str, xyz: Sequence[float], xyzw: Sequence[float]) -> Any:
            return t["geometry_msgs/msg/TransformStamped"](
                header=make_header(store, ros1, T0_NS, parent), child_frame_id=child,
                transform=t["geometry_msgs/msg/Transform"](translation=vec3(store, xyz), rotation=quat(store, xyzw)),
            )

        first = t["tf2_msgs/msg/TFMessage"](transforms=[
            stamped("world", "a", (1, 0, 0), (0, 0, 0, 2)),  # not normalized: normalized on add
            stamped("world", "b", (0, 1, 0), (0, 0, 0, 1)),
            stamped("world", "zero", (0, 0, 0), (0, 0, 0, 0)),  # no rotation: rejected
        ])
        second = t["tf2_msgs/msg/TFMessage"](transforms=[stamped("b", "a", (0, 0, 1), (0, 0, 0, 1))])  # a moves
        return [("/tf", "tf2_msgs/msg/TFMessage", first), ("/tf", "tf2_msgs/msg/TFMessage", second)]

    first, second = only(round_trip(tmp_path, "ros1", build), "/tf")
    tf = TfBuffer()
    tf.add(first, static=False)
    assert tf.rejected == 1 and tf.lookup("world", "zero") is None
    np.testing.assert_allclose(tf.lookup("world", "a"), [1, 0, 0, 0, 0, 0, 1])
    tf.add(second, static=False)
    np.testing.assert_allclose(tf.lookup("world", "a"), [0, 1, 1, 0, 0, 0, 1])  # now world -> b -> a
    np.testing.assert_allclose(tf.lookup("b", "a"), [0, 0, 1, 0, 0, 0, 1])


def test_fast_field_extractors_match_flatten(tmp_path):
    """The converter's shortcuts for hot streams give exactly what the generic flatten gives."""
    from oneshot_lerobot.bags.decoders import flatten
    from oneshot_lerobot.bags.episode_writer import _FAST_FIELDS
    from oneshot_lerobot.bags.reader import deserialize, opened_bag
    from oneshot_lerobot.bags.writer import BagWriter

    bag = tmp_path / "w.bag"
    with BagWriter(bag, "ros1") as w:
        w.write_wrench("/ft", log_ns=1, stamp_ns=1, frame_id="f", force=(1.5, -2, 3), torque=(0.1, 0.2, -0.3))
    with opened_bag(bag) as r:
        for conn, _, raw in r.messages():
            msg = deserialize(r, conn, raw)
            fast = _FAST_FIELDS[(conn.msgtype, "wrench")](msg)
            assert np.array_equal(fast, flatten(msg, "wrench")[0])
    pose_bag = SHARED_FIXTURES / "bags" / "human_pose_demo_ros1.bag"
    with opened_bag(pose_bag) as r:
        for i, (conn, _, raw) in enumerate(r.messages()):
            msg = deserialize(r, conn, raw)
            assert np.array_equal(_FAST_FIELDS[(conn.msgtype, "")](msg), flatten(msg, "")[0])
            if i > 20:
                break
