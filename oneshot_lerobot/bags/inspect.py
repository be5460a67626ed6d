"""Inspect rosbags before converting them: what is in a bag, how regular it is, and a starting recipe.

``inspect_bag`` reads a ROS1 ``.bag``, a ROS2 bag folder (SQLite3 or MCAP) or a bare ``.mcap`` / ``.db3`` file in
**one pass** over all topics and reports, per topic: message type, count, mean rate, the largest gap between
messages and how many gaps exceed three median periods, the skew between log (receive) time and header stamp,
image size and encoding, joint names, TF edges, latching, and whether the type can be deserialized at all.

It deserializes only what it needs, so a minute of 640x480 images at 30 Hz (2 GB) takes seconds:

* header stamps are read straight from the serialized bytes (a ``std_msgs/Header`` leads every stamped message;
  the raw reading is checked against the deserialized first message of the topic), sampled evenly over at most
  ``max_header_samples`` messages;
* images: only the first message of a topic is deserialized; width, height and encoding of the sampled
  messages are read from the bytes just after the header (the pixel data is never decoded);
* ``JointState`` and ``TFMessage``: an even sample of a few hundred messages; ``std_msgs/String``: all of them
  (they are small), for the category vocabulary.

Types that neither the bag embeds nor a standard typestore (ROS1 Noetic, ROS2 Humble, latest ROS2) knows, and
that no ``msg_definitions`` file supplies, are reported as not deserializable; the topic is still counted.

``suggest_recipe`` turns reports into a :class:`~oneshot_lerobot.bags.recipe.Recipe` a user edits, and
``write_recipe`` writes it with a comment header, refusing to overwrite.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import os
import re
import struct
import tempfile
from array import array
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from .decoders import header_stamp_ns
from .reader import BagReadError, opened_bag
from .recipe import DEFAULT_MAX_AGE, CameraSpec, ImageStreamSpec, Recipe, StreamSpec

__all__ = [
    "BagReadError",
    "BagReport",
    "TopicReport",
    "format_report",
    "inspect_bag",
    "suggest_recipe",
    "write_recipe",
]

# ------------------------------------------------------------------------------------------------ constants
STORAGE_ROS1: Final = "ros1"
STORAGE_ROS2_SQLITE3: Final = "ros2-sqlite3"
STORAGE_ROS2_MCAP: Final = "ros2-mcap"
STORAGE_BARE_MCAP: Final = "bare-mcap"
STORAGE_BARE_DB3: Final = "bare-db3"

IMAGE: Final = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE: Final = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO: Final = "sensor_msgs/msg/CameraInfo"
JOINT_STATE: Final = "sensor_msgs/msg/JointState"
TF_MESSAGE: Final = "tf2_msgs/msg/TFMessage"
STRING: Final = "std_msgs/msg/String"
WRENCH_STAMPED: Final = "geometry_msgs/msg/WrenchStamped"
WRENCH: Final = "geometry_msgs/msg/Wrench"
HEADER: Final = "std_msgs/msg/Header"

DEPTH_ENCODINGS: Final = frozenset({"16UC1", "32FC1", "mono16"})
GAP_FACTOR: Final = 3.0  # a gap is a period longer than this many median periods
JOINT_SAMPLES: Final = 50  # JointState messages deserialized per topic (names merged over them)
TF_SAMPLES: Final = 300  # TFMessage messages deserialized per topic (edges merged over them)
MAX_CATEGORIES: Final = 256  # distinct std_msgs/String values kept per topic; more is free text, not a category
IMAGE_FALLBACK_SAMPLES: Final = 30  # images deserialized for header stamps when the raw reading does not apply
HELD_PERIODS: Final = 3.0  # suggested max_age: this many periods (at least DEFAULT_MAX_AGE)
DEFAULT_TASK: Final = "TODO: describe the task in one sentence"

POSE_NAMES: Final = ("x", "y", "z", "qx", "qy", "qz", "qw")
XYZ_NAMES: Final = ("x", "y", "z")
TWIST_NAMES: Final = ("vx", "vy", "vz", "wx", "wy", "wz")
WRENCH_NAMES: Final = ("fx", "fy", "fz", "tx", "ty", "tz")

# message type -> (field to read, feature names) for pose-like / vector-like observations
GEOMETRY_STREAMS: Final[dict[str, tuple[str, tuple[str, ...]]]] = {
    "geometry_msgs/msg/Pose": ("", POSE_NAMES),
    "geometry_msgs/msg/PoseStamped": ("pose", POSE_NAMES),
    "geometry_msgs/msg/PoseWithCovariance": ("pose", POSE_NAMES),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose.pose", POSE_NAMES),
    "geometry_msgs/msg/Transform": ("", POSE_NAMES),
    "geometry_msgs/msg/TransformStamped": ("transform", POSE_NAMES),
    "nav_msgs/msg/Odometry": ("pose.pose", POSE_NAMES),
    "geometry_msgs/msg/Point": ("", XYZ_NAMES),
    "geometry_msgs/msg/PointStamped": ("point", XYZ_NAMES),
    "geometry_msgs/msg/Vector3": ("", XYZ_NAMES),
    "geometry_msgs/msg/Vector3Stamped": ("vector", XYZ_NAMES),
    "geometry_msgs/msg/Twist": ("", TWIST_NAMES),
    "geometry_msgs/msg/TwistStamped": ("twist", TWIST_NAMES),
}
SCALAR_TYPES: Final[dict[str, str]] = {  # std_msgs scalar -> dtype
    **{f"std_msgs/msg/{n}": "float32" for n in ("Float32", "Float64", "Bool")},
    **{f"std_msgs/msg/{n}": "int64" for n in ("Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32",
                                              "UInt64", "Byte", "Char")},
}
ARRAY_TYPES: Final[dict[str, str]] = {  # std_msgs multi-array -> dtype
    **{f"std_msgs/msg/{n}MultiArray": "float32" for n in ("Float32", "Float64")},
    **{f"std_msgs/msg/{n}MultiArray": "int64" for n in ("Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16",
                                                        "UInt32", "UInt64", "Byte")},
}


# ------------------------------------------------------------------------------------------------ reports
@dataclass(frozen=True)
class TopicReport:
    """What one topic holds. Times in s, skews in ms (log time minus header stamp: positive = received later)."""

    topic: str
    msgtype: str
    count: int
    rate_hz: float | None = None  # (count - 1) / (last - first log time)
    median_period_s: float | None = None
    max_gap_s: float | None = None  # largest interval between consecutive log times
    n_gaps: int = 0  # intervals longer than GAP_FACTOR median periods
    first_ns: int | None = None
    last_ns: int | None = None
    has_header: bool | None = None  # None: type unknown
    skew_ms_median: float | None = None
    skew_ms_p95: float | None = None
    skew_samples: int = 0  # sampled messages with a non-zero header stamp
    unstamped_samples: int = 0  # sampled messages whose header stamp is zero (the publisher did not stamp)
    latched: bool = False  # ROS1 latching=1, ROS2 transient_local durability
    deserializable: bool = True
    error: str | None = None  # why it does not deserialize (or a definition problem)
    width: int | None = None  # sensor_msgs/Image (first message)
    height: int | None = None
    encodings: tuple[str, ...] = ()  # sensor_msgs/Image encodings seen (sampled)
    formats: tuple[str, ...] = ()  # sensor_msgs/CompressedImage formats seen
    joint_names: tuple[str, ...] = ()  # sensor_msgs/JointState, merged by name over the sampled messages
    tf_edges: tuple[tuple[str, str], ...] = ()  # tf2_msgs/TFMessage (parent, child) seen
    categories: tuple[str, ...] = ()  # std_msgs/String values, in order of first appearance
    categories_truncated: bool = False  # more than MAX_CATEGORIES distinct values
    array_length: int | None = None  # std_msgs/*MultiArray: len(data) of the first message
    deserialized: int = 0  # messages this inspection deserialized (diagnostic)

    @property
    def stamped(self) -> bool:
        """Its header stamps can be trusted for alignment (a header, and non-zero stamps in it)."""
        return bool(self.has_header) and self.skew_samples > 0

    @property
    def is_depth(self) -> bool:
        """An image topic that carries depth (by encoding; by name when the type could not be read)."""
        if self.msgtype == IMAGE and self.encodings:
            return bool(DEPTH_ENCODINGS & set(self.encodings))
        if self.msgtype == COMPRESSED_IMAGE and self.formats:
            return any("compresseddepth" in f.lower() or "16uc1" in f.lower() or "32fc1" in f.lower()
                       for f in self.formats)
        return "depth" in self.topic.lower()

    def details(self) -> str:
        """A short human-readable summary of the type-specific findings."""
        parts: list[str] = []
        if not self.deserializable:
            parts.append(f"NOT DESERIALIZABLE: {self.error or 'type unknown'}")
        elif self.error:
            parts.append(f"warning: {self.error}")
        if self.width is not None:
            parts.append(f"{self.width}x{self.height} {'/'.join(self.encodings)}".rstrip())
        if self.formats:
            parts.append("format " + "/".join(self.formats))
        if self.joint_names:
            parts.append(f"{len(self.joint_names)} joints: " + _shorten(", ".join(self.joint_names), 60))
        if self.tf_edges:
            parts.append(_shorten(", ".join(f"{p}->{c}" for p, c in self.tf_edges), 70))
        if self.categories:
            more = "+" if self.categories_truncated else ""
            parts.append(f"{len(self.categories)}{more} values: " + _shorten(", ".join(self.categories), 60))
        if self.array_length is not None:
            parts.append(f"{self.array_length} values")
        if self.latched:
            parts.append("latched")
        if self.has_header is False:
            parts.append("no header")
        elif self.has_header and self.unstamped_samples:
            parts.append(f"{self.unstamped_samples} of {self.unstamped_samples + self.skew_samples} sampled header "
                         "stamps are zero")
        return "; ".join(parts)


@dataclass(frozen=True)
class BagReport:
    """One bag: its container, size, time span, and every topic."""

    path: Path
    storage: str  # ros1 | ros2-sqlite3 | ros2-mcap | bare-mcap | bare-db3
    size_bytes: int
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: tuple[TopicReport, ...] = ()
    msg_definitions: tuple[str, ...] = ()  # .msg files used for types the bag does not embed

    @property
    def start(self) -> float | None:
        """First log time, s since the epoch."""
        return None if self.start_ns is None else self.start_ns / 1e9

    @property
    def end(self) -> float | None:
        """Last log time, s since the epoch."""
        return None if self.end_ns is None else self.end_ns / 1e9

    @property
    def duration(self) -> float:
        """Last minus first log time, s (0 for an empty bag)."""
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) / 1e9

    def topic(self, name: str) -> TopicReport:
        """The report of topic ``name`` (KeyError naming the topics there are)."""
        for t in self.topics:
            if t.topic == name:
                return t
        raise KeyError(f"{self.path}: no topic {name!r} (topics: {', '.join(t.topic for t in self.topics)})")

    def __contains__(self, name: object) -> bool:
        return any(t.topic == name for t in self.topics)


# ------------------------------------------------------------------------------------------------ opening
def _storage_of(path: Path) -> str:
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise BagReadError(f"{path}: a folder without metadata.yaml is not a ROS2 bag")
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            ident = str(info.get("storage_identifier", "sqlite3"))
        except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagReadError(f"{meta}: unreadable rosbag2 metadata ({exc})") from exc
        return {"sqlite3": STORAGE_ROS2_SQLITE3, "mcap": STORAGE_ROS2_MCAP}.get(ident, f"ros2-{ident}")
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return STORAGE_ROS1
    if suffix == ".mcap":
        return STORAGE_BARE_MCAP
    if suffix == ".db3":
        return STORAGE_BARE_DB3
    raise BagReadError(f"{path}: not a bag (expected a .bag file, a ROS2 bag folder, a .mcap or a .db3 file)")


def _size_of(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _missing_types(fielddefs: dict[str, Any], name: str) -> list[str]:
    """Types ``name`` needs that ``fielddefs`` lacks (``name`` itself included)."""
    from rosbags.interfaces import Nodetype

    missing: list[str] = []
    seen: set[str] = set()
    stack = [name]
    while stack:
        n = stack.pop()
        if n in seen:
            continue
        seen.add(n)
        if n not in fielddefs:
            missing.append(n)
            continue
        for _, (kind, detail) in fielddefs[n][1]:
            if kind == Nodetype.NAME:
                stack.append(detail)
            elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and detail[0][0] == Nodetype.NAME:
                stack.append(detail[0][1])
    return missing


# ------------------------------------------------------------------------------------------------ raw reading
class _Raw:
    """Reads the leading fields of a serialized message without deserializing it (ROS1 or CDR)."""

    __slots__ = ("buf", "pos", "base", "ros1", "u32", "i32")

    def __init__(self, buf: bytes | memoryview, ros1: bool) -> None:
        self.buf = buf
        self.ros1 = ros1
        if ros1:
            self.pos = self.base = 0
            little = True
        else:
            if len(buf) < 4 or buf[0] != 0:
                raise ValueError("not a plain CDR message")
            little = buf[1] in (1, 3)
            self.pos = self.base = 4
        self.u32 = struct.Struct("<I" if little else ">I")
        self.i32 = struct.Struct("<i" if little else ">i")

    def _align4(self) -> None:
        if not self.ros1:
            self.pos += (-(self.pos - self.base)) % 4

    def uint32(self) -> int:
        self._align4()
        (v,) = self.u32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def int32(self) -> int:
        self._align4()
        (v,) = self.i32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.uint32()
        if n > len(self.buf) - self.pos:
            raise ValueError("string runs past the message")
        raw = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        if not self.ros1:
            raw = raw.rstrip(b"\x00")
        return raw.decode("utf-8", errors="replace")

    def strings(self) -> list[str]:
        n = self.uint32()
        if n > len(self.buf) - self.pos:
            raise ValueError("sequence runs past the message")
        return [self.string() for _ in range(n)]

    def header_stamp_ns(self, with_seq: bool) -> int:
        if with_seq:
            self.uint32()
        sec = self.uint32() if self.ros1 else self.int32()
        nsec = self.uint32()
        self.string()  # frame_id
        return sec * 1_000_000_000 + nsec


# ------------------------------------------------------------------------------------------------ one pass
class _Sampler:
    """Evenly spaced indices over a stream of unknown length: keeps every ``stride``-th item and doubles the
    stride (dropping every other kept item) whenever twice ``limit`` items are held."""

    __slots__ = ("limit", "stride", "items")

    def __init__(self, limit: int) -> None:
        self.limit = max(int(limit), 1)
        self.stride = 1
        self.items: list[Any] = []

    def due(self, index: int) -> bool:
        return index % self.stride == 0

    def add(self, item: Any) -> None:
        self.items.append(item)
        if len(self.items) >= 2 * self.limit:
            self.items = self.items[::2]
            self.stride *= 2

    def result(self) -> list[Any]:
        items = self.items
        if len(items) <= self.limit:
            return items
        keep = np.unique(np.linspace(0, len(items) - 1, self.limit).round().astype(int))
        return [items[i] for i in keep]


@dataclass
class _TopicState:
    topic: str
    msgtype: str
    latched: bool = False
    times: array = field(default_factory=lambda: array("q"))
    deserializable: bool = True
    error: str | None = None
    has_header: bool | None = None
    raw_header: bool = False  # header stamps read from the bytes
    header_seq: bool = False  # ROS1 header layout (seq first)
    skew: _Sampler | None = None  # (log_ns, header_ns[, extra]) samples
    deser: _Sampler | None = None  # messages to deserialize (JointState, TF)
    deser_budget: int = 0
    fallback_left: int = 0  # images deserialized for stamps when the raw reading is off
    width: int | None = None
    height: int | None = None
    encodings: dict[str, None] = field(default_factory=dict)
    formats: dict[str, None] = field(default_factory=dict)
    joints: dict[str, None] = field(default_factory=dict)
    edges: dict[tuple[str, str], None] = field(default_factory=dict)
    categories: dict[str, None] = field(default_factory=dict)
    categories_truncated: bool = False
    sampling_failed: bool = False
    array_length: int | None = None
    deserialized: int = 0


def _latched(conn: Any) -> bool:
    from rosbags.interfaces import ConnectionExtRosbag1, ConnectionExtRosbag2, QosDurability

    ext = conn.ext
    if isinstance(ext, ConnectionExtRosbag1):
        return ext.latching == 1
    if isinstance(ext, ConnectionExtRosbag2):
        return any(getattr(q, "durability", None) == QosDurability.TRANSIENT_LOCAL
                   for q in ext.offered_qos_profiles or ())
    return False


def _first_field_is_header(fielddefs: dict[str, Any], msgtype: str) -> bool:
    from rosbags.interfaces import Nodetype

    fields = fielddefs.get(msgtype, ((), ()))[1]
    if not fields:
        return False
    name, (kind, detail) = fields[0]
    return kind == Nodetype.NAME and detail == HEADER


def _header_has_seq(fielddefs: dict[str, Any]) -> bool:
    fields = fielddefs.get(HEADER, ((), ()))[1]
    return bool(fields) and fields[0][0] == "seq"


def inspect_bag(path: str | Path, msg_definitions: Sequence[str | Path] = (), *,
                max_header_samples: int = 2000) -> BagReport:
    """Inspect one bag in a single pass over its messages (see the module docstring for what is read).

    Types defined nowhere (not embedded, not in ``msg_definitions``, not in a standard typestore) do not stop
    the inspection: their topics are counted and timed, and reported with ``deserializable=False``.

    Raises:
        BagReadError: The path is not a bag, or the bag cannot be opened or read (the message says why).
    """
    path = Path(path)
    if path.name == "metadata.yaml":
        path = path.parent
    with opened_bag(path, msg_definitions) as reader:
        storage = _storage_of(path)
        ros1 = not reader.is2
        fielddefs = reader.typestore.fielddefs
        seq = _header_has_seq(fielddefs)
        states: dict[str, _TopicState] = {}
        for conn in reader.connections:
            st = states.get(conn.topic)
            if st is None:
                st = states[conn.topic] = _new_state(conn.topic, conn.msgtype, fielddefs, seq, max_header_samples)
            st.latched |= _latched(conn)

        deserialize = reader.deserialize
        try:
            for conn, log_ns, raw in reader.messages():
                st = states[conn.topic]
                index = len(st.times)
                st.times.append(log_ns)
                if not st.deserializable:
                    continue
                if index == 0:
                    _first_message(st, deserialize, raw, log_ns, ros1)
                    continue
                if st.skew is not None and st.skew.due(index):
                    _sample_stamp(st, deserialize, raw, log_ns, ros1)
                if st.deser is not None:
                    if st.deser.due(index):
                        st.deser.add(index)
                        _sample_raw(st, deserialize, raw, index)
                elif st.msgtype == STRING and not (st.categories_truncated or st.sampling_failed):
                    _sample_raw(st, deserialize, raw, index)
        except Exception as exc:  # noqa: BLE001 - a damaged bag, reported in one line with its path
            text = " ".join(str(exc).split()) or type(exc).__name__
            raise BagReadError(f"cannot read bag {path}: {text} (the file is truncated or corrupt)") from None

    topics = tuple(_finish(st) for st in sorted(states.values(), key=lambda s: s.topic))
    firsts = [t.first_ns for t in topics if t.first_ns is not None]
    lasts = [t.last_ns for t in topics if t.last_ns is not None]
    return BagReport(
        path=path, storage=storage, size_bytes=_size_of(path), message_count=sum(t.count for t in topics),
        start_ns=min(firsts) if firsts else None, end_ns=max(lasts) if lasts else None, topics=topics,
        msg_definitions=tuple(str(Path(p).resolve()) for p in msg_definitions),
    )


def _new_state(topic: str, msgtype: str, fielddefs: dict[str, Any], seq: bool, max_header_samples: int
               ) -> _TopicState:
    st = _TopicState(topic, msgtype)
    missing = _missing_types(fielddefs, msgtype)
    if missing:
        st.deserializable = False
        st.error = (f"no definition of {', '.join(missing)} (neither in the bag nor in a standard typestore; "
                    "pass the .msg file with --msg-def)")
        return st
    st.has_header = _first_field_is_header(fielddefs, msgtype)
    st.header_seq = seq
    st.raw_header = st.has_header
    if st.has_header:
        st.skew = _Sampler(max_header_samples)
    if msgtype == JOINT_STATE:
        st.deser = _Sampler(JOINT_SAMPLES)
    elif msgtype == TF_MESSAGE:
        st.deser = _Sampler(TF_SAMPLES)
    if msgtype == IMAGE:
        st.fallback_left = IMAGE_FALLBACK_SAMPLES
    return st


def _deser(st: _TopicState, deserialize: Any, raw: bytes) -> Any:
    st.deserialized += 1
    return deserialize(raw, st.msgtype)


def _first_message(st: _TopicState, deserialize: Any, raw: bytes, log_ns: int, ros1: bool) -> None:
    """Deserialize the first message: proves the type reads, fills image size, checks the raw header reading."""
    try:
        msg = _deser(st, deserialize, raw)
    except Exception as exc:  # noqa: BLE001 - any failure means "does not deserialize"
        text = " ".join(str(exc).split())
        st.deserializable, st.error = False, f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        st.skew = st.deser = None
        return
    if st.has_header:
        stamp = header_stamp_ns(msg)
        raw_ok = False
        with suppress(Exception):
            r = _Raw(raw, ros1)
            raw_ok = (r.header_stamp_ns(st.header_seq) or None) == stamp
            if raw_ok and st.msgtype == IMAGE:
                raw_ok = (r.uint32(), r.uint32(), r.string()) == (msg.height, msg.width, msg.encoding)
            elif raw_ok and st.msgtype == COMPRESSED_IMAGE:
                raw_ok = r.string() == msg.format
            elif raw_ok and st.msgtype == JOINT_STATE:
                raw_ok = r.strings() == [str(n) for n in msg.name]
        st.raw_header = raw_ok
        _add_stamp(st, log_ns, stamp)
    if st.msgtype == IMAGE:
        st.width, st.height = int(msg.width), int(msg.height)
        st.encodings[str(msg.encoding)] = None
    elif st.msgtype == COMPRESSED_IMAGE:
        st.formats[str(msg.format)] = None
    elif st.msgtype in ARRAY_TYPES:
        with suppress(Exception):
            st.array_length = len(msg.data)
    if st.deser is not None:
        st.deser.add(0)
    _sample_message(st, msg)


def _add_stamp(st: _TopicState, log_ns: int, stamp: int | None) -> None:
    """One skew sample; a zero stamp (publisher did not stamp) is counted, not sampled."""
    assert st.skew is not None
    st.skew.add(None if stamp is None else (log_ns, stamp))


def _sample_stamp(st: _TopicState, deserialize: Any, raw: bytes, log_ns: int, ros1: bool) -> None:
    if st.raw_header:
        try:
            r = _Raw(raw, ros1)
            stamp = r.header_stamp_ns(st.header_seq) or None
            if st.msgtype == IMAGE:
                r.uint32()
                r.uint32()
                st.encodings.setdefault(r.string(), None)
            elif st.msgtype == COMPRESSED_IMAGE:
                st.formats.setdefault(r.string(), None)
            elif st.msgtype == JOINT_STATE:
                for name in r.strings():
                    st.joints.setdefault(name, None)
        except (ValueError, struct.error):
            return
        _add_stamp(st, log_ns, stamp)
        return
    if st.msgtype in (IMAGE, COMPRESSED_IMAGE):  # do not decode many images just for their stamps
        if st.fallback_left <= 0:
            return
        st.fallback_left -= 1
    with suppress(Exception):
        _add_stamp(st, log_ns, header_stamp_ns(_deser(st, deserialize, raw)))


def _sample_raw(st: _TopicState, deserialize: Any, raw: bytes, index: int) -> None:
    """Deserialize one more message of a sampled topic; one that fails ends the sampling with a note."""
    try:
        msg = _deser(st, deserialize, raw)
    except Exception as exc:  # noqa: BLE001 - reported on the topic, the inspection goes on
        text = " ".join(str(exc).split()) or type(exc).__name__
        st.error = f"message {index} does not deserialize ({text}); later messages not sampled"
        st.deser = None
        st.sampling_failed = True
        return
    _sample_message(st, msg)


def _sample_message(st: _TopicState, msg: Any) -> None:
    """Collect joint names / TF edges / string values from one deserialized message."""
    if st.msgtype == JOINT_STATE:
        for name in msg.name:
            st.joints.setdefault(str(name), None)
    elif st.msgtype == TF_MESSAGE:
        for tf in msg.transforms:
            st.edges.setdefault((str(tf.header.frame_id), str(tf.child_frame_id)), None)
    elif st.msgtype == STRING:
        value = str(msg.data)
        if value not in st.categories:
            if len(st.categories) >= MAX_CATEGORIES:
                st.categories_truncated = True
            else:
                st.categories[value] = None


def _finish(st: _TopicState) -> TopicReport:
    times = np.frombuffer(st.times, dtype=np.int64) if len(st.times) else np.zeros(0, dtype=np.int64)
    if times.size > 1 and np.any(times[1:] < times[:-1]):
        times = np.sort(times)
    count = int(times.size)
    rate = median = max_gap = None
    n_gaps = 0
    if count >= 2:
        span = (times[-1] - times[0]) / 1e9
        rate = float((count - 1) / span) if span > 0 else None
        diffs = np.diff(times) / 1e9
        median = float(np.median(diffs))
        max_gap = float(diffs.max())
        if median > 0:
            n_gaps = int(np.count_nonzero(diffs > GAP_FACTOR * median))
    skew_med = skew_p95 = None
    n_skew = unstamped = 0
    if st.skew is not None:
        sampled = st.skew.result()
        samples = [x for x in sampled if x is not None]
        unstamped = len(sampled) - len(samples)
        if samples:
            skew = np.array([(log - hdr) / 1e6 for log, hdr in samples], dtype=np.float64)
            skew_med, skew_p95 = float(np.median(skew)), float(np.percentile(skew, 95))
            n_skew = int(skew.size)
    return TopicReport(
        topic=st.topic, msgtype=st.msgtype, count=count, rate_hz=rate, median_period_s=median, max_gap_s=max_gap,
        n_gaps=n_gaps, first_ns=int(times[0]) if count else None, last_ns=int(times[-1]) if count else None,
        has_header=st.has_header if st.deserializable else None, skew_ms_median=skew_med, skew_ms_p95=skew_p95,
        skew_samples=n_skew, unstamped_samples=unstamped, latched=st.latched, deserializable=st.deserializable,
        error=st.error,
        width=st.width, height=st.height, encodings=tuple(st.encodings), formats=tuple(st.formats),
        joint_names=tuple(st.joints), tf_edges=tuple(st.edges), categories=tuple(st.categories),
        categories_truncated=st.categories_truncated, array_length=st.array_length, deserialized=st.deserialized,
    )


# ------------------------------------------------------------------------------------------------ formatting
def _shorten(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"  # pragma: no cover


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_report(report: BagReport | Sequence[BagReport]) -> str:
    """A terminal table: per bag a header line (format, duration, size) and one row per topic."""
    reports = [report] if isinstance(report, BagReport) else list(report)
    blocks: list[str] = []
    for r in reports:
        start = ("" if r.start_ns is None else
                 ", from " + _dt.datetime.fromtimestamp(r.start_ns / 1e9, _dt.timezone.utc)
                 .strftime("%Y-%m-%d %H:%M:%S UTC"))
        head = (f"{r.path}  [{r.storage}]  {r.duration:.2f} s, {_human_size(r.size_bytes)}, "
                f"{r.message_count} messages, {len(r.topics)} topics{start}")
        rows = [("topic", "type", "count", "rate Hz", "max gap s", "skew ms med/p95", "details")]
        for t in r.topics:
            gap = _fmt(t.max_gap_s, ".3f") + (f" ({t.n_gaps} gaps)" if t.n_gaps else "")
            skew = "-" if t.skew_ms_median is None else f"{t.skew_ms_median:.1f}/{t.skew_ms_p95:.1f}"
            rows.append((t.topic, t.msgtype, str(t.count), _fmt(t.rate_hz, ".1f"), gap, skew, t.details()))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
        right = {2, 3, 4}
        lines = [head]
        for k, row in enumerate(rows):
            cells = [row[i].rjust(widths[i]) if i in right and k else row[i].ljust(widths[i])
                     for i in range(len(widths))]
            lines.append(("  " + "  ".join(cells) + "  " + row[-1]).rstrip())
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


# ------------------------------------------------------------------------------------------------ recipes
def _slug(text: str) -> str:
    s = re.sub(r"[^0-9A-Za-z_]+", "_", text).strip("_").lower()
    return re.sub(r"_+", "_", s) or "unnamed"


def _segments(topic: str) -> list[str]:
    return [s for s in topic.split("/") if s]


def _max_age(rate: float | None) -> float:
    if not rate or rate <= 0:
        return DEFAULT_MAX_AGE
    return max(DEFAULT_MAX_AGE, math.ceil(HELD_PERIODS / rate * 100) / 100)


@dataclass
class _Merged:
    """One topic over all reports."""

    topic: str
    msgtype: str
    reports: list[TopicReport]
    n_bags: int  # bags it appears in

    @property
    def first(self) -> TopicReport:
        return self.reports[0]

    @property
    def rate(self) -> float | None:
        rates = [r.rate_hz for r in self.reports if r.rate_hz]
        return min(rates) if rates else None

    @property
    def has_header(self) -> bool:
        """Header stamps usable (a header with non-zero stamps) in the bags that have the topic."""
        return any(r.stamped for r in self.reports)

    @property
    def deserializable(self) -> bool:
        return any(r.deserializable for r in self.reports)

    def union(self, attr: str) -> tuple[Any, ...]:
        out: dict[Any, None] = {}
        for r in self.reports:
            for v in getattr(r, attr):
                out.setdefault(v, None)
        return tuple(out)


def _merge(reports: Sequence[BagReport]) -> list[_Merged]:
    merged: dict[tuple[str, str], _Merged] = {}
    for rep in reports:
        for t in rep.topics:
            m = merged.get((t.topic, t.msgtype))
            if m is None:
                merged[(t.topic, t.msgtype)] = _Merged(t.topic, t.msgtype, [t], 1)
            else:
                m.reports.append(t)
                m.n_bags += 1
    return sorted(merged.values(), key=lambda m: m.topic)


_TRANSPORTS: Final = ("/compressed", "/compressedDepth", "/theora", "/zstd")


def _strip_transport(topic: str) -> str:
    for suffix in _TRANSPORTS:
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _suggest_cameras(merged: list[_Merged], n_bags: int) -> list[CameraSpec]:
    images = [m for m in merged if m.msgtype in (IMAGE, COMPRESSED_IMAGE) and m.deserializable and
              any(r.count for r in m.reports)]
    raw_topics = {m.topic for m in images if m.msgtype == IMAGE}
    # the same stream in two transports: keep the raw one
    images = [m for m in images if not (m.msgtype == COMPRESSED_IMAGE and _strip_transport(m.topic) in raw_topics)]
    infos = {m.topic for m in merged if m.msgtype == CAMERA_INFO}

    groups: dict[str, list[_Merged]] = {}
    for m in images:
        segs = _segments(_strip_transport(m.topic))
        groups.setdefault(_slug(segs[0]) if segs else "camera", []).append(m)
    assigned: dict[str, list[_Merged]] = {}
    for name, members in groups.items():
        depth = [m for m in members if m.first.is_depth]
        rgb = [m for m in members if not m.first.is_depth]
        if len(depth) <= 1 and len(rgb) <= 1:
            assigned.setdefault(name, []).extend(members)
            continue
        for m in members:  # several colour (or depth) streams under one name: one camera per stream
            segs = _segments(_strip_transport(m.topic))
            sub = _slug("_".join(segs[:-1]) if len(segs) > 1 else segs[0])
            while sub in assigned:
                sub += "_2"
            assigned[sub] = [m]

    cameras: list[CameraSpec] = []
    for name in sorted(assigned):
        members = assigned[name]
        rgb = next((m for m in members if not m.first.is_depth), None)
        depth = next((m for m in members if m.first.is_depth), None)

        def spec(m: _Merged | None) -> ImageStreamSpec | None:
            if m is None:
                return None
            return ImageStreamSpec(topic=m.topic, stamp="header" if m.has_header else "log", max_age=_max_age(m.rate))

        info = None
        for m in (rgb, depth):
            if m is None:
                continue
            parent = _strip_transport(m.topic).rsplit("/", 1)[0]
            if f"{parent}/camera_info" in infos:
                info = f"{parent}/camera_info"
                break
        if info is None:
            prefix = "/" + "/".join(_segments(members[0].topic)[:1])
            candidates = sorted(t for t in infos if t.startswith(prefix + "/"))
            info = candidates[0] if len(candidates) == 1 else None
        present_everywhere = all(m.n_bags == n_bags for m in members)
        cameras.append(CameraSpec(name=name, rgb=spec(rgb), depth=spec(depth), info=info,
                                  required=present_everywhere))
    return cameras


def suggest_recipe(reports: Sequence[BagReport], *, fps: int = 30, task: str | None = None) -> Recipe:
    """A starting recipe from one or more inspected bags (of the same setup): cameras from the image topics,
    observation streams from joint states, wrenches, poses and std_msgs numbers, ground truth from /tf edges and
    std_msgs/String topics. Raises ValueError when nothing in the bags maps onto a feature."""
    reports = list(reports)
    if not reports:
        raise ValueError("suggest_recipe needs at least one bag report")
    n_bags = len(reports)
    merged = _merge(reports)
    cameras = _suggest_cameras(merged, n_bags)

    keys: set[str] = {f"observation.images.{c.name}" for c in cameras}

    def key_for(prefix: str, name: str) -> str:
        key = f"{prefix}{name}"
        n = 2
        while key in keys:
            key = f"{prefix}{name}_{n}"
            n += 1
        keys.add(key)
        return key

    observations: list[StreamSpec] = []
    truth: list[StreamSpec] = []
    usable = [m for m in merged if m.deserializable and any(r.count for r in m.reports)]
    everywhere = {m.topic: m.n_bags == n_bags for m in usable}

    def stamp(m: _Merged) -> str:
        return "header" if m.has_header else "log"

    # joint states first: the robot's state is the natural first observation
    def primary_first(ms: list[_Merged]) -> list[_Merged]:
        """Candidates for one named feature (observation.state, observation.wrench): the most regular and
        fastest topic first, the others keep a topic-derived name."""
        return sorted(ms, key=lambda m: (m.n_bags != n_bags, any(r.n_gaps for r in m.reports),
                                         -(len(m.union("joint_names"))), -(m.rate or 0.0), m.topic))

    for m in primary_first([m for m in usable if m.msgtype == JOINT_STATE]):
        joints = m.union("joint_names")
        if not joints:
            continue
        name = "state" if not any(s.key == "observation.state" for s in observations) else _slug(m.topic)
        observations.append(StreamSpec(key=key_for("observation.", name), topic=m.topic, type=m.msgtype,
                                       field="position", joints=joints, names=joints, stamp=stamp(m),
                                       max_age=_max_age(m.rate)))
    for m in primary_first([m for m in usable if m.msgtype in (WRENCH_STAMPED, WRENCH)]):
        name = "wrench" if "observation.wrench" not in keys else _slug(m.topic)
        observations.append(StreamSpec(key=key_for("observation.", name), topic=m.topic, type=m.msgtype,
                                       field="wrench" if m.msgtype == WRENCH_STAMPED else "", names=WRENCH_NAMES,
                                       stamp=stamp(m), max_age=_max_age(m.rate)))
    for m in usable:
        if m.msgtype in GEOMETRY_STREAMS:
            fld, names = GEOMETRY_STREAMS[m.msgtype]
            observations.append(StreamSpec(key=key_for("observation.", _slug(m.topic)), topic=m.topic,
                                           type=m.msgtype, field=fld, names=names, stamp=stamp(m),
                                           max_age=_max_age(m.rate)))
        elif m.msgtype in SCALAR_TYPES:
            name = _slug(m.topic)
            observations.append(StreamSpec(key=key_for("observation.", name), topic=m.topic, type=m.msgtype,
                                           field="data", names=(name,), dtype=SCALAR_TYPES[m.msgtype],
                                           stamp=stamp(m), max_age=_max_age(m.rate)))
        elif m.msgtype in ARRAY_TYPES:
            name = _slug(m.topic)
            lengths = {r.array_length for r in m.reports if r.array_length is not None}
            names = tuple(f"{name}_{i}" for i in range(lengths.pop())) if len(lengths) == 1 else None
            observations.append(StreamSpec(key=key_for("observation.", name), topic=m.topic, type=m.msgtype,
                                           field="data", names=names or None, dtype=ARRAY_TYPES[m.msgtype],
                                           stamp=stamp(m), max_age=_max_age(m.rate)))
    # ground truth: dynamic TF edges and string topics (phases, labels)
    for m in (m for m in usable if m.msgtype == TF_MESSAGE):
        static = _segments(m.topic)[-1:] == ["tf_static"] or any(r.latched for r in m.reports)
        if static:
            continue
        for parent, child in m.union("tf_edges"):
            truth.append(StreamSpec(key=key_for("ground_truth.", _slug(child)), topic=m.topic, type=m.msgtype,
                                    tf=(parent, child), names=POSE_NAMES, stamp="header", max_age=_max_age(m.rate),
                                    required=False))
    for m in (m for m in usable if m.msgtype == STRING):
        if any(r.categories_truncated for r in m.reports):
            continue  # free text, not a category
        categories = m.union("categories")
        if not categories:
            continue
        truth.append(StreamSpec(key=key_for("ground_truth.", _slug(m.topic)), topic=m.topic, type=m.msgtype,
                                field="data", dtype="category", categories=categories, stamp="log",
                                max_age=_max_age(m.rate), required=False))

    observations = [dataclasses.replace(s, required=i == 0 and everywhere.get(s.topic, False))
                    for i, s in enumerate(observations)]
    if not cameras and not observations and not truth:
        names = ", ".join(str(r.path) for r in reports)
        raise ValueError(f"nothing in {names} maps onto a dataset feature (no readable image, joint state, "
                         "wrench, pose, number, tf or string topic)")
    msg_defs = tuple(dict.fromkeys(d for r in reports for d in r.msg_definitions))
    return Recipe(fps=int(fps), task=task if task is not None else DEFAULT_TASK, cameras=tuple(cameras),
                  streams=tuple(observations + truth), msg_definitions=msg_defs)


def write_recipe(recipe: Recipe, path: str | Path, reports: Sequence[BagReport] = (), *,
                 overwrite: bool = False) -> Path:
    """Write ``recipe`` as YAML with a comment naming the bags it was suggested from; refuses an existing file
    unless ``overwrite``. The file appears complete or not at all."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"recipe already exists: {path} (pass --overwrite to replace it)")
    bags = ", ".join(str(r.path) for r in reports) or "<no bags>"
    text = f"# suggested by oneshot inspect from {bags}; edit freely\n" + recipe.to_yaml()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with suppress(OSError):
            os.unlink(tmp)
        raise
    return path
