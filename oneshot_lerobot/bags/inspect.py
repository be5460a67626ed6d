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

Header stamps (and TF transform stamps) far off the log time are reported in plain words: such a topic's clock
is not the log clock (simulation time, an unsynchronised machine; see :mod:`~oneshot_lerobot.bags.clocks`).

The report types live in :mod:`~oneshot_lerobot.bags.report`, the table in
:mod:`~oneshot_lerobot.bags.report_format`, the byte reader in :mod:`~oneshot_lerobot.bags.raw`, and the recipe
suggestion (``suggest_recipe``, ``write_recipe``) in :mod:`~oneshot_lerobot.bags.suggest`; all are importable
from here too.
"""

from __future__ import annotations

import struct
from array import array
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from .clocks import header_offsets_s
from .decoders import header_stamp_ns
from .raw import RawReader
from .reader import BagReadError, opened_bag
from .report import (
    ARRAY_TYPES,
    COMPRESSED_IMAGE,
    HEADER,
    IMAGE,
    JOINT_STATE,
    STRING,
    TF_MESSAGE,
    BagReport,
    TopicReport,
)
from .report_format import format_report
from .suggest import suggest_recipe, write_recipe
from .tf import transform_stamps_ns

__all__ = [
    "BagReadError",
    "BagReport",
    "TopicReport",
    "format_report",
    "inspect_bag",
    "suggest_recipe",
    "write_recipe",
]

STORAGE_ROS1: Final = "ros1"
STORAGE_ROS2_SQLITE3: Final = "ros2-sqlite3"
STORAGE_ROS2_MCAP: Final = "ros2-mcap"
STORAGE_BARE_MCAP: Final = "bare-mcap"
STORAGE_BARE_DB3: Final = "bare-db3"

GAP_FACTOR: Final = 3.0  # a gap is a period longer than this many median periods
JOINT_SAMPLES: Final = 50  # JointState messages deserialized per topic (names merged over them)
TF_SAMPLES: Final = 300  # TFMessage messages deserialized per topic (edges and stamps merged over them)
MAX_CATEGORIES: Final = 256  # distinct std_msgs/String values kept per topic; more is free text, not a category
IMAGE_FALLBACK_SAMPLES: Final = 30  # images deserialized for header stamps when the raw reading does not apply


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
    tf_stamps: list[tuple[int, int]] = field(default_factory=list)  # (log_ns, newest transform stamp) sampled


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
                        _sample_raw(st, deserialize, raw, index, log_ns)
                elif st.msgtype == STRING and not (st.categories_truncated or st.sampling_failed):
                    _sample_raw(st, deserialize, raw, index, log_ns)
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
            r = RawReader(raw, ros1)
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
    _sample_message(st, msg, log_ns)


def _add_stamp(st: _TopicState, log_ns: int, stamp: int | None) -> None:
    """One skew sample; a zero stamp (publisher did not stamp) is counted, not sampled."""
    assert st.skew is not None
    st.skew.add(None if stamp is None else (log_ns, stamp))


def _sample_stamp(st: _TopicState, deserialize: Any, raw: bytes, log_ns: int, ros1: bool) -> None:
    if st.raw_header:
        try:
            r = RawReader(raw, ros1)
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


def _sample_raw(st: _TopicState, deserialize: Any, raw: bytes, index: int, log_ns: int) -> None:
    """Deserialize one more message of a sampled topic; one that fails ends the sampling with a note."""
    try:
        msg = _deser(st, deserialize, raw)
    except Exception as exc:  # noqa: BLE001 - reported on the topic, the inspection goes on
        text = " ".join(str(exc).split()) or type(exc).__name__
        st.error = f"message {index} does not deserialize ({text}); later messages not sampled"
        st.deser = None
        st.sampling_failed = True
        return
    _sample_message(st, msg, log_ns)


def _sample_message(st: _TopicState, msg: Any, log_ns: int) -> None:
    """Collect joint names / TF edges and stamps / string values from one deserialized message."""
    if st.msgtype == JOINT_STATE:
        for name in msg.name:
            st.joints.setdefault(str(name), None)
    elif st.msgtype == TF_MESSAGE:
        for tf in msg.transforms:
            st.edges.setdefault((str(tf.header.frame_id), str(tf.child_frame_id)), None)
        newest = max(transform_stamps_ns(msg), default=None)
        if newest is not None:
            st.tf_stamps.append((log_ns, newest))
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
    tf_skew = header_offsets_s(st.tf_stamps)
    return TopicReport(
        topic=st.topic, msgtype=st.msgtype, count=count, rate_hz=rate, median_period_s=median, max_gap_s=max_gap,
        n_gaps=n_gaps, first_ns=int(times[0]) if count else None, last_ns=int(times[-1]) if count else None,
        has_header=st.has_header if st.deserializable else None, skew_ms_median=skew_med, skew_ms_p95=skew_p95,
        skew_samples=n_skew, unstamped_samples=unstamped, latched=st.latched, deserializable=st.deserializable,
        error=st.error,
        width=st.width, height=st.height, encodings=tuple(st.encodings), formats=tuple(st.formats),
        joint_names=tuple(st.joints), tf_edges=tuple(st.edges), categories=tuple(st.categories),
        categories_truncated=st.categories_truncated, array_length=st.array_length, deserialized=st.deserialized,
        tf_skew_ms_median=None if tf_skew is None else tf_skew * 1e3, tf_stamp_samples=len(st.tf_stamps),
    )
