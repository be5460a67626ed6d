"""What `inspect` finds in a bag: one `TopicReport` per topic and a `BagReport` per bag (plain data, no I/O).

Times in s, skews in ms (log time minus header stamp: positive = received later). `details()` is the one-cell
summary of a topic's type-specific findings; `report_format.format_report` lays reports out as a table.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final

from .clocks import clock_notes, describe_offset, on_log_clock

__all__ = ["BagReport", "TopicReport", "shorten"]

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
SCALAR_TYPES: Final[dict[str, str]] = {  # std_msgs scalar -> dtype
    **{f"std_msgs/msg/{n}": "float32" for n in ("Float32", "Float64", "Bool")},
    **{
        f"std_msgs/msg/{n}": "int64"
        for n in ("Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32", "UInt64", "Byte", "Char")
    },
}
ARRAY_TYPES: Final[dict[str, str]] = {  # std_msgs multi-array -> dtype
    **{f"std_msgs/msg/{n}MultiArray": "float32" for n in ("Float32", "Float64")},
    **{
        f"std_msgs/msg/{n}MultiArray": "int64"
        for n in ("Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32", "UInt64", "Byte")
    },
}


def shorten(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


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
    tf_skew_ms_median: float | None = (
        None  # tf2_msgs/TFMessage: log time minus the transforms' stamps (sampled)
    )
    tf_stamp_samples: int = 0

    @property
    def static_tf(self) -> bool:
        """A /tf_static-like topic: its transforms hold at every time, so its stamps are on no clock."""
        return self.msgtype == TF_MESSAGE and (self.latched or self.topic.endswith("tf_static"))

    @property
    def clock_offset_s(self) -> float | None:
        """Median log time minus the stamps a recipe would align it on with `stamp: header` (s): the header
        stamps, or a TF topic's transform stamps; None when it has none (or is static TF)."""
        if self.stamped and self.skew_ms_median is not None:
            return self.skew_ms_median / 1e3
        if self.tf_skew_ms_median is not None and not self.static_tf:
            return self.tf_skew_ms_median / 1e3
        return None

    @property
    def on_log_clock(self) -> bool | None:
        """Whether its stamps run on the log clock (None: no stamps to tell); see `clocks.CLOCK_AGREEMENT_S`."""
        offset = self.clock_offset_s
        return None if offset is None else on_log_clock(offset)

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
            return any(
                "compresseddepth" in f.lower() or "16uc1" in f.lower() or "32fc1" in f.lower()
                for f in self.formats
            )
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
            parts.append(f"{len(self.joint_names)} joints: " + shorten(", ".join(self.joint_names), 60))
        if self.tf_edges:
            parts.append(shorten(", ".join(f"{p}->{c}" for p, c in self.tf_edges), 70))
        if self.categories:
            more = "+" if self.categories_truncated else ""
            parts.append(f"{len(self.categories)}{more} values: " + shorten(", ".join(self.categories), 60))
        if self.array_length is not None:
            parts.append(f"{self.array_length} values")
        if self.on_log_clock is False:
            which = "transform stamps" if self.msgtype == TF_MESSAGE else "header clock"
            parts.append(f"{which} not the log clock: {describe_offset(self.clock_offset_s)}")
        if self.latched:
            parts.append("latched")
        if self.has_header is False:
            parts.append("no header")
        elif self.has_header and self.unstamped_samples:
            parts.append(
                f"{self.unstamped_samples} of {self.unstamped_samples + self.skew_samples} sampled header "
                "stamps are zero"
            )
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

    def clock_notes(self) -> list[str]:
        """Plain words about topics whose stamps are not on the log clock, and whether they agree among
        themselves ([] when every stamped topic is on the log clock)."""
        return clock_notes({t.topic: t.clock_offset_s for t in self.topics if t.clock_offset_s is not None})
