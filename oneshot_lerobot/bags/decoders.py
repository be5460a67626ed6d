"""Turn deserialized ROS messages into numpy arrays: images, depth, intrinsics, numeric fields, joints, TF.

Why this module exists: the converter maps arbitrary topics onto dataset features, and each message family has
its own traps, settled here once as pure functions on the message objects ``rosbags`` deserializes (ROS1 and
ROS2 alike; they differ in field names such as ``CameraInfo.K`` vs ``.k`` and in ``Header.seq``):

* **Images.** ``Image.data`` is a flat byte array whose rows may be padded (``step`` > ``width * bpp``) and
  whose multi-byte pixels may be big-endian. Pixels are read through a strided view of the buffer (no per-pixel
  Python, no intermediate copies) and copied once into the result. ``CompressedImage`` (jpeg, png, and the
  ``compressedDepth`` transport) is decoded with OpenCV.
* **Depth** comes as ``16UC1`` / ``mono16`` millimetres or ``32FC1`` metres; both become ``uint16``
  millimetres, 0 meaning "no reading" (the ROS convention for 16-bit depth): NaN, inf, <= 0 and anything beyond
  the 16-bit range (65.535 m) map to 0.
* **Numeric fields.** :func:`flatten` turns any message or sub-field into a float64 vector with stable dotted
  names, in definition order (``position.x`` ...), skipping headers, strings and time stamps, so a recipe can
  point at ``wrench``, ``pose`` or a custom type without code.
* **Joints.** ``JointState`` name order may change between messages (and publishers may send subsets), so
  values are merged by name into the recipe's joint order, NaN where a joint is absent.
* **TF** lives in :mod:`oneshot_lerobot.bags.tf` (the buffer of the tree's latest transforms).

Units are SI: metres, radians, nanoseconds (depth in millimetres, as the ROS 16-bit convention and LeRobot depth
videos use).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, Final

import cv2
import numpy as np

from ..constants import NS_PER_S
from ..errors import OneShotError

__all__ = [
    "DEPTH_ENCODINGS",
    "NO_DEPTH",
    "RGB_ENCODINGS",
    "CameraIntrinsics",
    "DecodeError",
    "decode_camera_info",
    "decode_depth_mm",
    "decode_rgb",
    "decode_string",
    "flatten",
    "header_stamp_ns",
    "joint_values",
    "time_ns",
]

MM_PER_M: Final[float] = 1000.0
NO_DEPTH: Final[int] = 0
"""Depth value meaning "no reading" (ROS convention for 16-bit depth images)."""
MAX_DEPTH_MM: Final[int] = int(np.iinfo(np.uint16).max)
MAX_DEPTH_M: Final[np.float32] = np.float32(MAX_DEPTH_MM / MM_PER_M)
"""Deepest 32FC1 value that fits the uint16 millimetre range; deeper readings become :data:`NO_DEPTH`."""

IMAGE_TYPE: Final[str] = "sensor_msgs/msg/Image"
COMPRESSED_TYPE: Final[str] = "sensor_msgs/msg/CompressedImage"

RGB_ENCODINGS: Final[dict[str, tuple[int, int | None]]] = {
    "rgb8": (3, None),
    "bgr8": (3, cv2.COLOR_BGR2RGB),
    "rgba8": (4, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, cv2.COLOR_BGRA2RGB),
    "mono8": (1, cv2.COLOR_GRAY2RGB),
}
"""``Image`` encodings :func:`decode_rgb` reads: channels per pixel and the OpenCV conversion to RGB (OpenCV
reads the strided view directly and writes the result: the one copy, several times faster than numpy's
channel shuffles)."""
RGB_CHANNELS: Final[int] = 3

DEPTH_ENCODINGS: Final[dict[str, np.dtype[Any]]] = {
    "16UC1": np.dtype(np.uint16),
    "mono16": np.dtype(np.uint16),
    "32FC1": np.dtype(np.float32),
}
"""``Image`` encodings :func:`decode_depth_mm` reads (element type; byte order comes from ``is_bigendian``)."""

JPEG_MAGIC: Final[bytes] = b"\xff\xd8\xff"
PNG_MAGIC: Final[bytes] = b"\x89PNG\r\n\x1a\n"
COMPRESSED_DEPTH: Final[str] = "compresseddepth"
"""Marker (lower-cased) in ``CompressedImage.format`` of the ``compressed_depth_image_transport`` plugin."""
COMPRESSED_DEPTH_HEADER_BYTES: Final[int] = 12
"""``ConfigHeader`` before the PNG: int32 format, float32 depthQuantA, float32 depthQuantB."""
COMPRESSED_DEPTH_HEADER: Final[np.dtype[Any]] = np.dtype([("format", "<i4"), ("quant_a", "<f4"), ("quant_b", "<f4")])
FLOAT_DEPTH_ENCODING: Final[str] = "32FC1"

HEADER_TYPE: Final[str] = "std_msgs/msg/Header"
TIME_TYPES: Final[frozenset[str]] = frozenset({"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"})
SKIPPED_TYPES: Final[frozenset[str]] = TIME_TYPES | {HEADER_TYPE}
"""Nested types :func:`flatten` leaves out: stamps are metadata, not signal."""
PADDING_FIELD: Final[str] = "structure_needs_at_least_one_member"
"""Dummy field ``rosbags`` gives ROS2 messages without fields (e.g. constants-only types)."""
FIELD_SEPARATOR: Final[str] = "."
CLASSVAR_PREFIX: Final[str] = "ClassVar"

JOINT_FIELDS: Final[tuple[str, ...]] = ("position", "velocity", "effort")


class DecodeError(OneShotError, ValueError):
    """A message that cannot be decoded as asked; the one-line message says what and what to do."""


# ---------------------------------------------------------------------------------------------- stamps


def header_stamp_ns(msg: Any) -> int | None:
    """Header stamp of ``msg`` in ns since the epoch.

    Returns:
        ``None`` when the message has no header, or when the stamp is zero: ROS publishers leave it at zero
        when they do not stamp, and such a "stamp" must not be aligned against (fall back to the log time).
    """
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    stamp_ns = time_ns(stamp)
    return stamp_ns or None


def time_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (ROS1 time is deserialized into the same type) in ns."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


# ---------------------------------------------------------------------------------------------- images


def decode_rgb(msg: Any, msgtype: str, *, topic: str = "") -> np.ndarray:
    """Decode a colour or grey image into RGB.

    Args:
        msg: A ``sensor_msgs/Image`` (:data:`RGB_ENCODINGS`; mono8 is replicated into three channels) or a
            ``sensor_msgs/CompressedImage`` (jpeg or png).
        msgtype: Its type name (``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``).
        topic: Named in error messages.

    Returns:
        (H, W, 3) uint8 RGB, a fresh C-contiguous array.

    Raises:
        DecodeError: Unsupported encoding or format, inconsistent size fields, or undecodable data.
    """
    if msgtype == COMPRESSED_TYPE:
        return _decode_compressed_rgb(msg, topic)
    _require_image_type(msgtype, topic, "an RGB image")
    encoding = str(msg.encoding)
    layout = RGB_ENCODINGS.get(encoding)
    if layout is None:
        raise DecodeError(
            f"unsupported image encoding {encoding!r}{_on(topic)}: supported: {', '.join(RGB_ENCODINGS)} "
            "(republish or convert the topic to one of them)"
        )
    channels, conversion = layout
    pixels = _pixel_view(msg, np.dtype(np.uint8), channels, topic)
    if pixels.size == 0:  # OpenCV refuses empty images
        return np.zeros((*pixels.shape[:2], RGB_CHANNELS), dtype=np.uint8)
    if conversion is None:
        return np.array(pixels)  # C-contiguous copy of the (possibly padded) view
    return cv2.cvtColor(pixels[..., 0] if channels == 1 else pixels, conversion)


def decode_depth_mm(msg: Any, msgtype: str, *, topic: str = "") -> np.ndarray:
    """Decode a depth image into millimetres.

    Args:
        msg: A ``sensor_msgs/Image`` (:data:`DEPTH_ENCODINGS`: ``16UC1``/``mono16`` in mm, ``32FC1`` in m) or a
            ``sensor_msgs/CompressedImage`` holding a 16-bit png (plain, or from ``compressedDepth``).
        msgtype: Its type name.
        topic: Named in error messages.

    Returns:
        (H, W) uint16 millimetres; :data:`NO_DEPTH` (0) where there is no reading: NaN, inf, <= 0, or deeper
        than 65.535 m.

    Raises:
        DecodeError: Unsupported encoding or format, inconsistent size fields, or undecodable data.
    """
    if msgtype == COMPRESSED_TYPE:
        return _decode_compressed_depth(msg, topic)
    _require_image_type(msgtype, topic, "a depth image")
    encoding = str(msg.encoding)
    dtype = DEPTH_ENCODINGS.get(encoding)
    if dtype is None:
        raise DecodeError(
            f"unsupported depth encoding {encoding!r}{_on(topic)}: supported: {', '.join(DEPTH_ENCODINGS)} "
            "(16-bit values in mm or 32-bit floats in m)"
        )
    byte_order = ">" if int(msg.is_bigendian) else "<"
    values = _pixel_view(msg, dtype.newbyteorder(byte_order), 1, topic)[..., 0]
    if dtype.kind == "f":
        return _metres_to_mm(values)
    return values.astype(np.uint16)  # the one copy; also swaps big-endian bytes


def _require_image_type(msgtype: str, topic: str, what: str) -> None:
    if msgtype != IMAGE_TYPE:
        raise DecodeError(
            f"cannot decode {msgtype}{_on(topic)} as {what}: expected {IMAGE_TYPE} or {COMPRESSED_TYPE} "
            "(point the recipe at an image topic)"
        )


def _pixel_view(msg: Any, dtype: np.dtype[Any], channels: int, topic: str) -> np.ndarray:
    """(H, W, channels) view of ``msg.data`` honouring ``step`` row padding; nothing is copied."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    pixel_bytes = channels * dtype.itemsize
    row_bytes = width * pixel_bytes
    if step < row_bytes:
        raise DecodeError(
            f"image step {step} is shorter than a row of {width} pixels of {pixel_bytes} bytes "
            f"({msg.encoding}){_on(topic)}: the message is malformed (check the publisher's step)"
        )
    data = np.frombuffer(msg.data, dtype=np.uint8) if not isinstance(msg.data, np.ndarray) else msg.data
    needed = step * (height - 1) + row_bytes if height and width else 0
    if data.size < needed:
        raise DecodeError(
            f"image data has {data.size} bytes, {height} rows of step {step} need {needed}{_on(topic)}: "
            "the message is truncated"
        )
    return np.ndarray(
        shape=(height, width, channels),
        dtype=dtype,
        buffer=np.ascontiguousarray(data, dtype=np.uint8),
        strides=(step, pixel_bytes, dtype.itemsize),
    )


def _metres_to_mm(metres: np.ndarray) -> np.ndarray:
    """float metres -> uint16 mm, rounded; invalid readings (NaN, inf, <= 0, > 65.535 m) -> :data:`NO_DEPTH`."""
    metres = metres.astype(np.float32, copy=False)
    valid = (metres > 0) & (metres <= MAX_DEPTH_M)  # NaN compares False: invalid too
    millimetres = np.rint(np.where(valid, metres, 0) * np.float32(MM_PER_M))
    return millimetres.astype(np.uint16)


def _compressed_bytes(msg: Any) -> np.ndarray:
    data = msg.data
    return data if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8)


def _decode_compressed_rgb(msg: Any, topic: str) -> np.ndarray:
    fmt = str(msg.format)
    if COMPRESSED_DEPTH in fmt.lower():
        raise DecodeError(
            f"CompressedImage format {fmt!r}{_on(topic)} is a compressed depth image, not a colour image "
            "(map the topic to a camera's depth stream)"
        )
    data = _compressed_bytes(msg)
    _image_codec(data, fmt, topic)
    flags = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    bgr = cv2.imdecode(data, flags)
    if bgr is None:
        raise DecodeError(f"cannot decode CompressedImage ({fmt!r}){_on(topic)}: the image data is corrupt")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=bgr)  # in place: imdecode's buffer is the one copy


def _image_codec(data: np.ndarray, fmt: str, topic: str) -> str:
    """``jpeg`` or ``png`` from the data's magic bytes (the ``format`` string is free text, often empty)."""
    head = data[: len(PNG_MAGIC)].tobytes()
    if head.startswith(JPEG_MAGIC):
        return "jpeg"
    if head.startswith(PNG_MAGIC):
        return "png"
    raise DecodeError(
        f"unsupported CompressedImage format {fmt!r}{_on(topic)}: supported: jpeg, png "
        "(the data starts with neither signature)"
    )


def _decode_compressed_depth(msg: Any, topic: str) -> np.ndarray:
    fmt = str(msg.format)
    data = _compressed_bytes(msg)
    header: np.ndarray | None = None
    if COMPRESSED_DEPTH in fmt.lower() and data[: len(PNG_MAGIC)].tobytes() != PNG_MAGIC:
        if data.size < COMPRESSED_DEPTH_HEADER_BYTES:
            raise DecodeError(f"compressedDepth image{_on(topic)} is shorter than its header: the data is corrupt")
        header = data[:COMPRESSED_DEPTH_HEADER_BYTES].view(COMPRESSED_DEPTH_HEADER)[0]
        data = data[COMPRESSED_DEPTH_HEADER_BYTES:]
    if _image_codec(data, fmt, topic) != "png":
        raise DecodeError(
            f"unsupported depth CompressedImage format {fmt!r}{_on(topic)}: supported: 16-bit png "
            "(jpeg is lossy and 8-bit: record depth raw or with compressedDepth png)"
        )
    decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise DecodeError(f"cannot decode depth png ({fmt!r}){_on(topic)}: the image data is corrupt")
    if decoded.dtype != np.uint16 or decoded.ndim != 2:
        raise DecodeError(
            f"depth png{_on(topic)} is {decoded.dtype} with shape {decoded.shape}: expected a single-channel "
            "16-bit png (millimetres)"
        )
    if header is not None and fmt.split(";", 1)[0].strip() == FLOAT_DEPTH_ENCODING:
        return _inverse_depth_to_mm(decoded, float(header["quant_a"]), float(header["quant_b"]))
    return decoded


def _inverse_depth_to_mm(inverse: np.ndarray, quant_a: float, quant_b: float) -> np.ndarray:
    """``compressedDepth`` 32FC1: depth[m] = quant_a / (inverse - quant_b), inverse 0 meaning no reading."""
    with np.errstate(divide="ignore", invalid="ignore"):
        metres = np.float32(quant_a) / (inverse.astype(np.float32) - np.float32(quant_b))
    metres[inverse == 0] = np.nan
    return _metres_to_mm(metres)


def _on(topic: str) -> str:
    return f" on {topic}" if topic else ""


# ---------------------------------------------------------------------------------------------- camera info


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of one camera from ``sensor_msgs/CameraInfo``.

    Attributes:
        width: Image width, pixels.
        height: Image height, pixels.
        K: (3, 3) float64 intrinsic matrix, pixels (all zero: the camera is uncalibrated).
        D: (n,) float64 distortion coefficients of ``distortion_model``.
        distortion_model: ROS model name (``plumb_bob``, ``rational_polynomial``, ``equidistant``, ...).
        frame_id: Optical frame of the camera.
    """

    width: int
    height: int
    K: np.ndarray  # noqa: N815 - the ROS name
    D: np.ndarray  # noqa: N815 - the ROS name
    distortion_model: str
    frame_id: str

    @property
    def calibrated(self) -> bool:
        """Whether ``K`` holds focal lengths (uncalibrated drivers publish zeros)."""
        return bool(self.K[0, 0] > 0 and self.K[1, 1] > 0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (plain lists and numbers)."""
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "D": self.D.tolist(),
            "distortion_model": self.distortion_model,
            "frame_id": self.frame_id,
        }


def decode_camera_info(msg: Any) -> CameraIntrinsics:
    """Read a ROS1 (``K``, ``D``) or ROS2 (``k``, ``d``) ``sensor_msgs/CameraInfo``.

    Raises:
        DecodeError: The message has no (or a malformed) intrinsic matrix.
    """
    k = np.asarray(_either(msg, "k", "K"), dtype=np.float64)
    if k.size != 9:
        raise DecodeError(f"CameraInfo K has {k.size} values, expected 9: the message is malformed")
    d = np.asarray(_either(msg, "d", "D"), dtype=np.float64).reshape(-1)
    return CameraIntrinsics(
        width=int(msg.width),
        height=int(msg.height),
        K=k.reshape(3, 3).copy(),
        D=d.copy(),
        distortion_model=str(msg.distortion_model),
        frame_id=str(msg.header.frame_id),
    )


def _either(msg: Any, ros2_name: str, ros1_name: str) -> Any:
    for name in (ros2_name, ros1_name):
        value = getattr(msg, name, None)
        if value is not None:
            return value
    raise DecodeError(
        f"{_type_name(msg)} has no field {ros2_name!r} or {ros1_name!r}: expected a sensor_msgs/CameraInfo"
    )


# ---------------------------------------------------------------------------------------------- fields


def flatten(msg: Any, field_path: str = "") -> tuple[np.ndarray, tuple[str, ...]]:
    """Numeric content of ``msg`` (or of its field at ``field_path``) as a float64 vector with names.

    Numbers and bools give one value; numeric arrays and sequences one value per element (``<field>.<i>``);
    nested messages recurse in field order, so Point/Vector3 give x y z, Quaternion x y z w, Pose
    ``position.*`` then ``orientation.*``, Transform ``translation.*`` ``rotation.*``, Wrench ``force.*``
    ``torque.*``, Twist ``linear.*`` ``angular.*``; sequences of messages give ``<field>.<i>.<sub>``. Headers,
    strings and time stamps are skipped. Names are relative to the selected field; a selected scalar or array
    is named by its own field name (``data``, ``data.0`` ...).

    Args:
        msg: A deserialized message.
        field_path: Dotted path (``pose``, ``wrench.force``, ``transforms.0.transform``; integers index
            sequences), ``""`` for the whole message.

    Raises:
        DecodeError: A path segment that does not exist (the message lists the fields that do), or nothing
            numeric at the path.
    """
    target = _navigate(msg, field_path)
    values: list[float] = []
    names: list[str] = []
    leaf_name = field_path.rsplit(FIELD_SEPARATOR, 1)[-1] if field_path else ""
    if _is_message(target):
        items = () if _type_name(target) in SKIPPED_TYPES else _message_items(target)
        for name, value in items:
            _collect(value, name, values, names)
    else:
        _collect(target, leaf_name, values, names)
    if not values:
        where = f"field {field_path!r} of {_type_name(msg)}" if field_path else _type_name(msg)
        raise DecodeError(
            f"nothing numeric in {where} (headers, strings and stamps are skipped): point `field:` at a number, "
            "an array or a message with numeric fields"
        )
    return np.asarray(values, dtype=np.float64), tuple(names)


def decode_string(msg: Any, field_path: str = "data") -> str:
    """The string at ``field_path`` (``std_msgs/String`` by default).

    Raises:
        DecodeError: The path does not exist or does not hold a string.
    """
    value = _navigate(msg, field_path)
    if not isinstance(value, str):
        raise DecodeError(
            f"field {field_path!r} of {_type_name(msg)} is not a string ({type(value).__name__}): point `field:` "
            "at a string field"
        )
    return value


def _navigate(msg: Any, field_path: str) -> Any:
    """Follow a dotted path; integer segments index sequences."""
    node = msg
    walked: list[str] = []
    for segment in field_path.split(FIELD_SEPARATOR) if field_path else ():
        node = _step(msg, node, segment, walked)
        walked.append(segment)
    return node


def _step(root: Any, node: Any, segment: str, walked: list[str]) -> Any:
    here = FIELD_SEPARATOR.join([*walked, segment])
    if _is_message(node):
        names = _field_names(type(node))
        if segment in names:
            return getattr(node, segment)
        raise DecodeError(
            f"no field {segment!r} at {here!r} in {_type_name(root)}: {_type_name(node)} has fields "
            f"{', '.join(names) or '(none)'}"
        )
    if _is_sequence(node) and segment.isdigit():
        index = int(segment)
        if index < len(node):
            return node[index]
        raise DecodeError(
            f"index {index} at {here!r} in {_type_name(root)} is out of range: the sequence has {len(node)} items"
        )
    raise DecodeError(
        f"cannot go into {segment!r} at {here!r} in {_type_name(root)}: "
        f"{FIELD_SEPARATOR.join(walked) or 'the message'} is a {type(node).__name__}, not a message"
    )


def _collect(value: Any, name: str, values: list[float], names: list[str]) -> None:
    """Append the numeric content of ``value`` under ``name`` (recursing into messages and sequences)."""
    if isinstance(value, (bool, int, float, np.bool_, np.integer, np.floating)):
        values.append(float(value))
        names.append(name)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            flat = value.reshape(-1)
            values.extend(flat.astype(np.float64).tolist())
            names.extend(_join(name, str(i)) for i in range(flat.size))
    elif _is_message(value):
        if _type_name(value) in SKIPPED_TYPES:
            return
        for sub_name, sub_value in _message_items(value):
            _collect(sub_value, _join(name, sub_name), values, names)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _collect(item, _join(name, str(i)), values, names)
    # str, bytes and anything else: not a signal


def _message_items(msg: Any) -> Iterator[tuple[str, Any]]:
    for name in _field_names(type(msg)):
        if name != PADDING_FIELD:
            yield name, getattr(msg, name)


@cache
def _field_names(cls: type) -> tuple[str, ...]:
    """Fields of a ``rosbags`` message class in definition order.

    ``rosbags`` annotates constants and the ``__msgtype__`` tag as the *string* ``"ClassVar[...]"``, which
    ``dataclasses`` does not recognize, so they show up among ``dataclasses.fields``: they are left out here.
    """
    return tuple(
        f.name
        for f in dataclasses.fields(cls)
        if not f.name.startswith("__") and not str(f.type).startswith(CLASSVAR_PREFIX)
    )


def _is_message(value: Any) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _is_sequence(value: Any) -> bool:
    return isinstance(value, (list, tuple, np.ndarray))


def _join(prefix: str, name: str) -> str:
    return f"{prefix}{FIELD_SEPARATOR}{name}" if prefix else name


def _type_name(msg: Any) -> str:
    return str(getattr(msg, "__msgtype__", type(msg).__name__))


# ---------------------------------------------------------------------------------------------- joints


def joint_values(msg: Any, joints: Sequence[str], field: str = "position") -> np.ndarray:
    """Values of ``joints`` (in that order) from a ``sensor_msgs/JointState``, merged by name.

    Args:
        msg: The JointState.
        joints: Joint names wanted, in output order.
        field: ``position`` (rad or m), ``velocity`` (rad/s or m/s) or ``effort`` (N*m or N).

    Returns:
        (len(joints),) float64; NaN for a joint this message does not carry (or carries no ``field`` for:
        publishers may leave a vector empty).

    Raises:
        DecodeError: Unknown ``field``, or a non-empty vector whose length differs from ``name``'s.
    """
    if field not in JOINT_FIELDS:
        raise DecodeError(f"unknown JointState field {field!r}: expected one of {', '.join(JOINT_FIELDS)}")
    names = list(msg.name)
    vector = np.asarray(getattr(msg, field), dtype=np.float64).reshape(-1)
    out = np.full(len(joints), np.nan, dtype=np.float64)
    if vector.size == 0:
        return out
    if vector.size != len(names):
        raise DecodeError(
            f"JointState has {len(names)} names but {vector.size} {field} values: the message is malformed"
        )
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        index.setdefault(name, i)  # a duplicated name: the first one wins
    for j, joint in enumerate(joints):
        i = index.get(joint)
        if i is not None:
            out[j] = vector[i]
    return out
