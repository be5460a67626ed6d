"""One bag into a LeRobot dataset in a single pass: messages are aligned and written as they are read.

Why one pass: on a bag of raw images the work is reading (Python) and video encoding (LeRobot's streaming encoder,
native threads); in one pass the two overlap, where a stamp-scan pass followed by a write pass would leave a core
idle during the scan.

A frame at time t is written as soon as its values are final: every stream present in the bag has a sample
stamped after t (so the zero-order hold at t can no longer change) or has ended. Frames start where every required
stream has a sample and stop at the end of the earliest-ending required stream (or at the episode window). Images
are kept raw until a frame takes them and decoded once; memory holds only the lag between streams.

A dry run (`dry_run=True`, `convert --dry-run`) makes the same pass and the same alignment decisions without
decoding images or writing anything: its `episodes` are the report the conversion would write.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import NS_PER_S, POSE_XYZW_NAMES, depth_key, image_key
from ..dataset_io.writing import ImageStats, stop_dataset_writers, wait_for_encoder
from ..errors import OneShotError
from .align import AlignmentError, StreamTiming, alignment_from_index
from .clocks import BagClock
from .recipe import Recipe, StreamSpec

MIN_DELIVERY_BOUND_NS = NS_PER_S // 2  # header-stamped samples are assumed to arrive within 0.5 s (or 2x the worst skew seen)
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_NAMES = POSE_XYZW_NAMES  # pose of child in parent, quaternion x y z w
CATEGORY_UNKNOWN = -1
EXTRINSICS_PARENTS = ("world", "map", "odom", "base_link", "base")  # frames a camera's extrinsics are given in


class ConversionError(OneShotError, ValueError):
    """A bag or recipe problem found during conversion; one line saying what, where and what to do."""


@dataclass
class _Series:
    """Samples of one recipe stream: stamps (ns), values, and for images the raw messages not yet used."""

    key: str
    topic: str
    stamp: str
    max_age: float
    required: bool
    msgtype: str = ""
    spec: StreamSpec | None = None  # None for camera streams
    camera: str | None = None
    kind: str | None = None  # "rgb" / "depth" for cameras
    stamps: list[int] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    skews_ns: list[int] = field(default_factory=list)
    names: tuple[str, ...] | None = None
    shape: tuple[int, ...] | None = None
    pending_raw: dict[int, tuple[Any, bytes]] = field(default_factory=dict)
    decoded: dict[int, np.ndarray] = field(default_factory=dict)
    ptr: int = -1  # index of the sample held at the current frame
    ended: bool = False
    max_skew: int = 0  # ns, largest log - header seen: how late a sample stamped t can still arrive
    foreign_clock: bool = False  # stamped on a header clock that is not the log clock (e.g. simulation time)

    def final_at(self, t: int, cursor: int) -> bool:
        """Can no sample stamped at or before t still arrive? Yes once one stamped after t has, or once the read
        cursor (log time) is past t by more than this stream's delivery delay (or the stream ended). On a foreign
        clock the cursor says nothing (simulation time need not run at wall-clock rate): only a later sample does."""
        if self.ended or (self.stamps and self.stamps[-1] > t):
            return True
        if self.foreign_clock:
            return False
        delay = 0 if self.stamp == "log" else max(MIN_DELIVERY_BOUND_NS, 2 * self.max_skew)
        return cursor > t + delay

    def add(self, stamp: int) -> int:
        if self.stamps and stamp < self.stamps[-1]:
            n = len(self.stamps)
            raise AlignmentError(
                f"{self.topic} ({self.key}): stamps go backwards at message {n} ({self.stamps[-1]} -> {stamp} ns); use "
                "`stamp: log` for this stream in the recipe if its header stamps are unreliable")
        self.stamps.append(stamp)
        return len(self.stamps) - 1


class BagToDataset:
    """Streams one bag into a LeRobot dataset created on the first frame (when every stream's layout is known)."""

    def __init__(self, bag: Path, recipe: Recipe, root: Path, repo_id: str, *, vcodec: str, progress=None,
                 clock: BagClock | None = None, dry_run: bool = False) -> None:
        self.bag, self.recipe, self.root, self.repo_id, self.vcodec = bag, recipe, root, repo_id, vcodec
        self.dry_run = dry_run
        self.duration_ns = 0  # the bag's last minus first log time
        self.progress = progress
        self.clock = clock  # None: probed when the bag opens
        self.image_stats: dict[str, ImageStats] = {}
        self.ds = None
        self.features: dict[str, dict] = {}
        self.series: list[_Series] = []
        self.intrinsics: dict[str, dict] = {}
        self.episodes: list[dict[str, Any]] = []
        self.histograms: dict[str, Any] = {}
        self.topics_in_bag: dict[str, str] = {}
        self._episode_frames: list[int] = []
        self._episode_index: dict[str, list[int]] = {}
        self._t0: int | None = None
        self._k = 0
        self._window: tuple[int | None, int | None] | None = None
        self._windows_pending: list[tuple[int | None, int | None]] = []
        self._marker_start: int | None = None
        self._cursor = 0  # log time of the message being read
        self._bag_start = 0  # the bag's first log time, on the alignment clock: the origin of spans and time ranges

    # ------------------------------------------------------------------------------------------ the pass
    def run(self) -> None:
        """Convert the bag; on any failure (Ctrl-C included) stop LeRobot's encoder and image-writer threads first,
        so nothing keeps writing into the folder the caller is about to remove."""
        try:
            self._run()
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        if self.ds is not None:
            stop_dataset_writers(self.ds)

    def _run(self) -> None:
        from .decoders import decode_camera_info, decode_string, flatten, header_stamp_ns, joint_values
        from .reader import check_types, deserialize, opened_bag
        from .tf import TfBuffer

        recipe = self.recipe
        with opened_bag(self.bag, recipe.msg_definitions) as reader:
            self.topics_in_bag = {c.topic: c.msgtype for c in reader.connections}
            present = {c.topic for c in reader.connections if getattr(c, "msgcount", 1) > 0}
            if self.clock is None:
                from .checks import probe_clocks

                self.clock = probe_clocks(reader, recipe, self.bag)
            self._build_series(present)
            wanted = {s.topic for s in self.series} | {c.info for c in recipe.cameras if c.info} | (
                {recipe.episodes.marker_topic} if recipe.episodes.marker_topic else set())
            if recipe.cameras or any(s.spec is not None and s.spec.tf is not None for s in self.series):
                # static transforms: chains for tf lookups, and the cameras' calibrated extrinsics
                wanted |= {t for t, m in self.topics_in_bag.items() if m == TF_TYPE and t.endswith("tf_static")}
            wanted &= present
            check_types(reader, wanted)
            self._bag_start = int(reader.start_time) - self.clock.offset_ns
            self._init_windows()
            self.duration_ns = int(reader.duration)
            self._set_progress_total(self.duration_ns)
            by_topic: dict[str, list[_Series]] = {}
            for s in self.series:
                by_topic.setdefault(s.topic, []).append(s)
            info_topics = {cam.info: cam.name for cam in recipe.cameras if cam.info}
            tf = TfBuffer()
            tf_topics = {t for t in wanted if self.topics_in_bag[t] == TF_TYPE}
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, log_ns, raw in reader.messages(connections=conns):
                self._cursor = log_ns - self.clock.offset_ns  # on the alignment clock
                topic = conn.topic
                targets = by_topic.get(topic, ())
                if targets and targets[0].kind is not None:  # an image: stamp now, decode when a frame takes it
                    s = targets[0]
                    stamp = _raw_header_stamp(reader, conn, raw, deserialize, header_stamp_ns)
                    if s.stamp == "header" and stamp is None:
                        raise ConversionError(f"{self.bag}: {topic} has no header stamp: use `stamp: log` for it in the recipe")
                    i = s.add(stamp if s.stamp == "header" else log_ns)
                    if stamp is not None:
                        s.skews_ns.append(log_ns - stamp)
                        s.max_skew = max(s.max_skew, log_ns - stamp)
                    s.pending_raw[i] = (conn, raw)
                    if s.shape is None:
                        s.shape = self._decode(s, i, reader, deserialize).shape
                else:
                    msg = deserialize(reader, conn, raw)
                    if topic in info_topics and info_topics[topic] not in self.intrinsics:
                        self.intrinsics[info_topics[topic]] = decode_camera_info(msg).to_dict()
                    if topic == recipe.episodes.marker_topic:
                        self._marker(decode_string(msg), self._cursor)
                    if topic in tf_topics:
                        tf.add(msg, static=topic.endswith("tf_static"))
                    for s in targets:
                        self._sample(s, msg, conn.msgtype, log_ns, tf, header_stamp_ns, flatten, joint_values, decode_string)
                self._emit_ready(reader, deserialize, final=False)
            for s in self.series:
                s.ended = True
            self._emit_ready(reader, deserialize, final=True)
            self._camera_extrinsics(tf)
            if self._window is not None and self._episode_frames:
                self._finish_episode()
        if not self.episodes:
            raise ConversionError(f"{self.bag}: no frame where every required stream has data: nothing to convert")
        if self.ds is not None:
            self.ds.finalize()
        total = getattr(self.progress, "total", None)
        if total is not None and total != self.progress.n:  # the span estimate was an upper bound: end at n of n
            self.progress.total = self.progress.n
            self.progress.refresh()

    def _set_progress_total(self, duration_ns: int) -> None:
        """Frames the bag's span holds (the episode windows', for a time-range split), known from its index."""
        reset = getattr(self.progress, "reset", None)
        if reset is None:
            return
        fps = self.recipe.fps
        if self.recipe.episodes.split == "time_ranges":
            end_s = duration_ns / NS_PER_S
            total = sum(int((min(b, end_s) - a) * fps) + 1 for a, b in self.recipe.episodes.time_ranges if a < end_s)
        else:
            total = duration_ns * fps // NS_PER_S + 1
        reset(total=max(int(total), 1))

    def _camera_extrinsics(self, tf) -> None:
        """Each camera's pose (optical frame from its CameraInfo) in the first root frame found in /tf_static."""
        for cam, info in self.intrinsics.items():
            frame = (info.get("frame_id") or "").lstrip("/")
            for parent in EXTRINSICS_PARENTS:
                pose = tf.lookup(parent, frame) if frame and parent in tf.frames else None
                if pose is not None:
                    info["extrinsics"] = {"parent": parent, "child": frame, "pose_xyz_qxyzw": [float(v) for v in pose]}
                    break

    # ------------------------------------------------------------------------------------------ samples
    def _build_series(self, present: set[str]) -> None:
        foreign = self.clock is not None and self.clock.aligned_on != "log"
        for cam in self.recipe.cameras:
            for kind, img in (("rgb", cam.rgb), ("depth", cam.depth)):
                if img is None or img.topic not in present:
                    continue
                key = image_key(cam.name) if kind == "rgb" else depth_key(cam.name)
                self.series.append(_Series(key, img.topic, img.stamp, img.max_age, cam.required,
                                           msgtype=self.topics_in_bag[img.topic], camera=cam.name, kind=kind,
                                           foreign_clock=foreign))
        for spec in self.recipe.streams:
            if spec.topic in present:
                self.series.append(_Series(spec.key, spec.topic, spec.stamp, spec.max_age, spec.required,
                                           msgtype=self.topics_in_bag[spec.topic], spec=spec, foreign_clock=foreign))

    def _sample(self, s: _Series, msg, msgtype: str, log_ns: int, tf, header_stamp_ns, flatten, joint_values,
                decode_string) -> None:
        spec = s.spec
        stamp = header_stamp_ns(msg)
        if spec.tf is not None:
            value = tf.lookup(*spec.tf)
            stamp = tf.stamp_of(*spec.tf)
            if value is None or (s.stamps and spec.stamp == "header" and stamp <= s.stamps[-1]):
                return  # no new sample of this chain in this message
            names = TF_NAMES
        elif spec.dtype == "category":
            text = decode_string(msg, spec.field or "data")
            vocab = spec.categories or ()
            value = np.array([vocab.index(text) if text in vocab else CATEGORY_UNKNOWN])
            names = (spec.key.rsplit(".", 1)[-1],)
        elif spec.joints is not None:
            value = joint_values(msg, spec.joints, spec.field or "position")
            names = tuple(spec.joints)
        elif (fast := _FAST_FIELDS.get((msgtype, spec.field))) is not None:
            value, names = fast(msg), s.names or ()  # hot 500 Hz streams: no reflection
            if not s.names:
                _, names = flatten(msg, spec.field)
        else:
            value, names = flatten(msg, spec.field)
        if spec.stamp == "header" and stamp is None:
            raise ConversionError(f"{self.bag}: {s.topic} ({msgtype}) has no header stamp: use `stamp: log` for "
                                  f"{spec.key} in the recipe")
        s.add(stamp if spec.stamp == "header" else log_ns)
        if stamp is not None:
            s.skews_ns.append(log_ns - stamp)
            s.max_skew = max(s.max_skew, log_ns - stamp)
        s.values.append(np.asarray(value, dtype=np.float64))
        if spec.tf is not None and tf.is_static(*spec.tf):
            s.ended = True  # a chain of static transforms: this value holds for the whole bag
        if s.names is None:
            s.names = tuple(spec.names) if spec.names else tuple(names)
            if len(s.names) != len(value):
                raise ConversionError(f"{self.recipe.source}: {spec.key}: {len(s.names)} names for {len(value)} values "
                                      f"from {s.topic}")

    def _decode(self, s: _Series, i: int, reader, deserialize) -> np.ndarray:
        from .decoders import decode_depth_mm, decode_rgb

        if i not in s.decoded:
            conn, raw = s.pending_raw.pop(i)
            msg = deserialize(reader, conn, raw)
            s.decoded[i] = (decode_rgb(msg, conn.msgtype, topic=s.topic) if s.kind == "rgb"
                            else decode_depth_mm(msg, conn.msgtype, topic=s.topic))
        return s.decoded[i]

    # ------------------------------------------------------------------------------------------ windows
    def _init_windows(self) -> None:
        split = self.recipe.episodes
        if split.split == "whole":
            self._windows_pending = [(None, None)]
        elif split.split == "time_ranges":
            self._windows_pending = [(self._bag_start + int(a * NS_PER_S), self._bag_start + int(b * NS_PER_S))
                                     for a, b in split.time_ranges]
        self._next_window()

    def _next_window(self) -> None:
        self._window = self._windows_pending.pop(0) if self._windows_pending else None
        self._t0, self._k = None, 0
        self._episode_frames, self._episode_index = [], {s.key: [] for s in self.series}

    def _marker(self, text: str, log_ns: int) -> None:
        split = self.recipe.episodes
        if text == split.marker_start:
            self._marker_start = log_ns
            if self._window is None:
                self._window = (log_ns, None)
                self._t0, self._k = None, 0
                self._episode_frames, self._episode_index = [], {s.key: [] for s in self.series}
        elif text == split.marker_end and self._window is not None and self._window[1] is None:
            self._window = (self._window[0], log_ns)

    # ------------------------------------------------------------------------------------------ frames
    def _emit_ready(self, reader, deserialize, *, final: bool) -> None:
        while self._window is not None:
            start, end = self._window
            if self._t0 is None:
                required = [s for s in self.series if s.required]
                if not required or any(not s.stamps for s in required):
                    if final and required and any(not s.stamps for s in required):
                        empty = next(s for s in required if not s.stamps)
                        raise ConversionError(f"{self.bag}: required stream {empty.key} ({empty.topic}) has no samples")
                    return
                t0 = max(int(s.stamps[0]) for s in required)
                self._t0 = t0 if start is None else max(t0, start)
            t = self._t0 + (self._k * NS_PER_S) // self.recipe.fps
            if end is not None and t > end:
                self._finish_episode()
                continue
            if end is None and self.recipe.episodes.split == "marker" and not final and self._cursor <= t:
                return  # a stop marker at or before t may still come
            if not final:
                if not all(s.final_at(t, self._cursor) for s in self.series):
                    return
            else:
                last_required = min((s.stamps[-1] for s in self.series if s.required and s.stamps), default=None)
                if last_required is None or t > last_required:
                    self._finish_episode()
                    continue
            self._emit(t, reader, deserialize)
            self._k += 1

    def _emit(self, t: int, reader, deserialize) -> None:
        row: dict[str, Any] = {"task": self.recipe.task}
        for s in self.series:
            n = len(s.stamps)
            while s.ptr + 1 < n and s.stamps[s.ptr + 1] <= t:
                s.ptr += 1
            self._episode_index[s.key].append(s.ptr)
        if self.dry_run:
            self._skip_frame(t)
            return
        if self.ds is None:
            self._create_dataset()
        from .depth import depth_frame_value

        for s in self.series:
            if s.key not in self.features:
                continue
            if s.kind is not None:
                if s.ptr < 0:
                    raise ConversionError(f"{s.topic}: no image at or before {t} ns")
                image = self._decode(s, s.ptr, reader, deserialize)
                for i in [i for i in s.decoded if i < s.ptr]:
                    del s.decoded[i]
                for i in [i for i in s.pending_raw if i < s.ptr]:
                    del s.pending_raw[i]  # dropped: no frame took it
                if s.kind == "rgb":
                    self.image_stats[s.key].add(image)
                    row[s.key] = image
                else:
                    self.histograms[s.key].add(image)
                    row[s.key] = depth_frame_value(image)
            else:
                dtype = np.int64 if s.spec.dtype == "category" else np.dtype(s.spec.dtype)
                if s.ptr >= 0:
                    row[s.key] = s.values[s.ptr].astype(dtype)
                else:
                    fill = CATEGORY_UNKNOWN if dtype == np.int64 else np.nan
                    row[s.key] = np.full(len(s.names or ()), fill, dtype=dtype)
        wait_for_encoder(self.ds)
        self.ds.add_frame(row)
        self._episode_frames.append(t)
        if self.progress is not None:
            self.progress.update(1)

    def _skip_frame(self, t: int) -> None:
        """A dry run's frame: checked like a written one, then the images no later frame can take are let go."""
        if not self._episode_frames and not self.episodes:
            self._check_video_sizes()
        for s in self.series:
            if s.kind is not None:
                if s.ptr < 0:
                    raise ConversionError(f"{s.topic}: no image at or before {t} ns")
                for i in [i for i in s.pending_raw if i < s.ptr]:
                    del s.pending_raw[i]
                for i in [i for i in s.decoded if i < s.ptr]:
                    del s.decoded[i]
        self._episode_frames.append(t)
        if self.progress is not None:
            self.progress.update(1)

    def _check_video_sizes(self) -> None:
        for s in self.series:
            if (s.kind == "rgb" and s.shape is not None and self.vcodec == "libsvtav1"
                    and min(s.shape[:2]) < SVTAV1_MIN_SIDE):
                h, w = s.shape[:2]
                raise ConversionError(f"{s.topic}: images are {w}x{h}; the AV1 encoder (libsvtav1) needs at least "
                                      f"{SVTAV1_MIN_SIDE} px a side: pass --vcodec h264")

    def _finish_episode(self) -> None:
        frames = np.asarray(self._episode_frames, dtype=np.int64)
        if frames.size < 2:
            raise ConversionError(f"{self.bag}: an episode has {frames.size} frame(s): the required streams overlap "
                                  "too little (check the topics' stamps and the recipe's max_age)")
        if not self.dry_run:
            self.ds.save_episode()
        streams = {}
        for s in self.series:
            timing = StreamTiming(s.key, np.asarray(s.stamps, dtype=np.int64), s.max_age, s.required)
            idx = np.asarray(self._episode_index[s.key], dtype=np.int64)
            streams[s.key] = alignment_from_index(timing, frames, idx).report()
        self.episodes.append({
            "start_s": round((frames[0] - self._bag_start) / NS_PER_S, 6),
            "end_s": round((frames[-1] - self._bag_start) / NS_PER_S, 6),
            "frames": int(frames.size),
            "first_frame_stamp_ns": int(frames[0]),
            "streams": streams,
        })
        self._next_window()

    def _create_dataset(self) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        from .depth import DepthHistogram, depth_feature

        self._check_video_sizes()
        for s in self.series:
            if s.kind == "rgb":
                h, w, c = s.shape
                self.features[s.key] = {"dtype": "video", "shape": (h, w, c), "names": ["height", "width", "channels"]}
                self.image_stats[s.key] = ImageStats(c)
            elif s.kind == "depth":
                self.features[s.key] = depth_feature(*s.shape)
                self.histograms[s.key] = DepthHistogram()
            elif s.values:
                dtype = "int64" if s.spec.dtype == "category" else s.spec.dtype
                self.features[s.key] = {"dtype": dtype, "shape": (len(s.values[0]),), "names": list(s.names)}
        use_videos = any(f["dtype"] == "video" for f in self.features.values())
        has_depth = any(f["dtype"] == "image" for f in self.features.values())
        self.ds = LeRobotDataset.create(self.repo_id, self.recipe.fps, self.features, root=self.root,
                                        robot_type=self.recipe.robot_type, use_videos=use_videos, vcodec=self.vcodec,
                                        streaming_encoding=use_videos,
                                        image_writer_threads=DEPTH_WRITER_THREADS if has_depth else 0)


DEPTH_WRITER_THREADS = 2  # PNG encoding of the packed depth runs beside the main loop
SVTAV1_MIN_SIDE = 32  # px: SVT-AV1 crashes (SIGFPE) on tiny frames (seen at 10x8; 64x48 encodes)


def _vec(v) -> list[float]:
    return [v.x, v.y, v.z]


def _wrench(msg) -> np.ndarray:
    w = msg.wrench
    return np.array(_vec(w.force) + _vec(w.torque))


def _pose(p) -> np.ndarray:
    return np.array(_vec(p.position) + [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])


#: (message type, field) -> direct extractor, same values and order as `decoders.flatten` (tested against it)
_FAST_FIELDS = {
    ("geometry_msgs/msg/WrenchStamped", "wrench"): _wrench,
    ("geometry_msgs/msg/PoseStamped", "pose"): lambda m: _pose(m.pose),
    ("geometry_msgs/msg/Pose", ""): _pose,
}


def _raw_header_stamp(reader, conn, raw, deserialize, header_stamp_ns) -> int | None:
    """Header stamp of an image message. Deserializing an Image is cheap (the pixel buffer is a view)."""
    return header_stamp_ns(deserialize(reader, conn, raw))


__all__ = ["BagToDataset", "ConversionError", "stop_dataset_writers"]
