"""rosbag -> LeRobot v3.0 dataset, through LeRobot's own writer.

Per bag (in its own process when there are several), two passes over the bag:
1. every wanted topic in one read: stamps of every stream, values of the small ones (wrench, joints, poses, tf,
   strings), camera intrinsics; images are only stamped, not decoded;
2. the image topics again, decoding only the messages some frame takes, straight into `add_frame` (RGB goes to
   LeRobot's streaming video encoder, depth is stored losslessly).
Frames sit on a fixed-fps grid inside the span where every required stream is fresh (align.py); each episode is
one bag or one split of it. Bags convert to temporary single-bag datasets in parallel and are merged with LeRobot's
`aggregate_datasets`. Everything is written into a hidden temporary folder beside `--out` and renamed into place at
the very end, so a failure or Ctrl-C leaves nothing half-written where the dataset should be.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .align import AlignmentError, StreamTiming, align, check_monotonic, frame_times, valid_span
from .recipe import Recipe, StreamSpec

NS_PER_S = 1_000_000_000
HASH_CHUNK = 8 * 1024 * 1024
PROVENANCE_FILE = "meta/conversion.json"
RECIPE_COPY = "meta/recipe.yaml"
DEFAULT_VCODEC = "libsvtav1"
ENCODER_POLL_S = 0.002  # s between checks of a full video encoder queue
DEPTH_WRITER_THREADS = 2  # 16-bit PNG encoding of depth runs beside the main loop (it costs ~10 ms a frame)
TF_TYPE = "tf2_msgs/msg/TFMessage"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CATEGORY_UNKNOWN = -1
TF_NAMES = ("x", "y", "z", "qx", "qy", "qz", "qw")  # pose of child in parent, quaternion x y z w


class ConversionError(ValueError):
    """A bag or recipe problem found during conversion; one line saying what, where and what to do."""


@dataclass
class EpisodeWindow:
    """Where one episode sits in its bag (ns, in the stamps' clock)."""

    start_ns: int | None = None
    end_ns: int | None = None


@dataclass
class _Stream:
    """What pass 1 collected for one recipe stream."""

    spec: StreamSpec
    msgtype: str = ""
    stamps: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)
    skews_ns: list[int] = field(default_factory=list)
    names: tuple[str, ...] | None = None


@dataclass
class _ImageStream:
    camera: str
    kind: str  # "rgb" or "depth"
    topic: str
    stamp: str
    max_age: float
    required: bool
    msgtype: str = ""
    stamps: list[int] = field(default_factory=list)
    skews_ns: list[int] = field(default_factory=list)
    shape: tuple[int, ...] | None = None

    @property
    def key(self) -> str:
        return f"observation.images.{self.camera}" if self.kind == "rgb" else f"observation.depth.{self.camera}"


def sha256_of(path: Path) -> str:
    """Content hash of a bag file, or of a bag folder's files in name order."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(f.relative_to(path).as_posix().encode())
        with f.open("rb") as fh:
            while chunk := fh.read(HASH_CHUNK):
                h.update(chunk)
    return h.hexdigest()


def _skew_stats(skews_ns: list[int]) -> dict[str, float] | None:
    if not skews_ns:
        return None
    a = np.asarray(skews_ns, dtype=np.float64) / 1e6
    return {"median_ms": round(float(np.median(a)), 3), "p95_ms": round(float(np.percentile(a, 95)), 3)}


# ------------------------------------------------------------------------------------------------ pass 1
@dataclass
class BagScan:
    """Everything pass 1 learns about one bag."""

    path: Path
    streams: list[_Stream]
    images: list[_ImageStream]
    intrinsics: dict[str, dict]
    markers: list[tuple[int, str]]  # (stamp ns, text) of the episode marker topic
    first_ns: int
    last_ns: int
    topics_in_bag: dict[str, str]
    unused_messages: dict[str, int]


def _resolve_topics(recipe: Recipe, topics_in_bag: dict[str, str], path: Path) -> None:
    """Refuse a bag that lacks a required topic (listing what it has) or carries a topic with another type."""
    wanted: list[tuple[str, bool, str | None]] = []
    for s in recipe.streams:
        wanted.append((s.topic, s.required, s.type))
    for cam in recipe.cameras:
        for img in (cam.rgb, cam.depth):
            if img is not None:
                wanted.append((img.topic, cam.required, None))
        if cam.info:
            wanted.append((cam.info, False, "sensor_msgs/msg/CameraInfo"))
    missing = sorted({t for t, req, _ in wanted if req and t not in topics_in_bag})
    if missing:
        have = ", ".join(f"{t} ({m})" for t, m in sorted(topics_in_bag.items()))
        raise ConversionError(f"{path}: required topic {missing[0]} is not in the bag; it has: {have}")
    for topic, _, msgtype in wanted:
        if msgtype and topic in topics_in_bag and _norm_type(topics_in_bag[topic]) != _norm_type(msgtype):
            raise ConversionError(f"{path}: topic {topic} carries {topics_in_bag[topic]}, the recipe expects {msgtype}")


def _norm_type(t: str) -> str:
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def scan_bag(path: Path, recipe: Recipe) -> BagScan:
    """Pass 1: one read of every wanted topic."""
    from .decoders import TfBuffer, decode_camera_info, decode_string, flatten, header_stamp_ns, joint_values
    from .reader import check_types, deserialize, opened_bag

    with opened_bag(path, recipe.msg_definitions) as reader:
        topics_in_bag = {c.topic: c.msgtype for c in reader.connections}
        _resolve_topics(recipe, topics_in_bag, path)
        wanted_topics = recipe.topics() & set(topics_in_bag)
        tf_topics = {s.topic for s in recipe.streams if s.tf is not None}
        if tf_topics:  # static transforms complete chains of a /tf lookup
            wanted_topics |= {t for t in topics_in_bag if topics_in_bag[t] == TF_TYPE and t.endswith("tf_static")}
        check_types(reader, wanted_topics)
        streams = [_Stream(spec=s) for s in recipe.streams if s.topic in topics_in_bag]
        by_topic: dict[str, list[_Stream]] = {}
        for st in streams:
            by_topic.setdefault(st.spec.topic, []).append(st)
            st.msgtype = topics_in_bag[st.spec.topic]
        images: list[_ImageStream] = []
        for cam in recipe.cameras:
            for kind, img in (("rgb", cam.rgb), ("depth", cam.depth)):
                if img is not None and img.topic in topics_in_bag:
                    images.append(_ImageStream(cam.name, kind, img.topic, img.stamp, img.max_age, cam.required,
                                               msgtype=topics_in_bag[img.topic]))
        image_by_topic = {i.topic: i for i in images}
        info_topics = {cam.info: cam.name for cam in recipe.cameras if cam.info}
        intrinsics: dict[str, dict] = {}
        markers: list[tuple[int, str]] = []
        tf = TfBuffer()
        unused: dict[str, int] = {}
        categories: dict[str, list[str]] = {s.spec.key: list(s.spec.categories or ()) for s in streams
                                            if s.spec.dtype == "category"}
        conns = [c for c in reader.connections if c.topic in wanted_topics]
        first_ns, last_ns = None, None
        for conn, log_ns, raw in reader.messages(connections=conns):
            first_ns = log_ns if first_ns is None else first_ns
            last_ns = log_ns
            topic = conn.topic
            msg = deserialize(reader, conn, raw)
            if topic in image_by_topic:
                img = image_by_topic[topic]
                stamp = header_stamp_ns(msg)
                if img.stamp == "header" and stamp is None:
                    raise ConversionError(f"{path}: {topic} has no header stamp: use `stamp: log` for it in the recipe")
                img.stamps.append(stamp if img.stamp == "header" else log_ns)
                if stamp is not None:
                    img.skews_ns.append(log_ns - stamp)
                if img.shape is None:
                    img.shape = _image_shape(msg, conn.msgtype, img.kind, topic)
            if topic in info_topics and info_topics[topic] not in intrinsics:
                intrinsics[info_topics[topic]] = decode_camera_info(msg).to_dict()
            if topic == recipe.episodes.marker_topic:
                markers.append((log_ns, decode_string(msg)))
            if conn.msgtype == TF_TYPE and topic in tf_topics | wanted_topics:
                tf.add(msg, static=topic.endswith("tf_static"))
            for st in by_topic.get(topic, ()):
                spec = st.spec
                stamp = header_stamp_ns(msg)
                if spec.tf is not None:
                    # a new sample whenever the chain parent -> child has a newer (oldest-edge) stamp
                    value = tf.lookup(*spec.tf)
                    stamp = tf.stamp_of(*spec.tf)
                    if value is None or (st.stamps and spec.stamp == "header" and stamp <= st.stamps[-1]):
                        continue
                    names = TF_NAMES
                elif spec.dtype == "category":
                    text = decode_string(msg, spec.field or "data")
                    vocab = categories[spec.key]
                    if text not in vocab and not spec.categories:
                        vocab.append(text)  # no fixed vocabulary: grow it in order of appearance
                    value = np.array([vocab.index(text) if text in vocab else CATEGORY_UNKNOWN])
                    names = (spec.key.rsplit(".", 1)[-1],)
                elif spec.joints is not None:
                    value = joint_values(msg, spec.joints, spec.field or "position")
                    names = tuple(spec.joints)
                else:
                    value, names = flatten(msg, spec.field)
                if spec.stamp == "header" and stamp is None:
                    raise ConversionError(
                        f"{path}: {topic} ({conn.msgtype}) has no header stamp: use `stamp: log` for {spec.key} in the recipe")
                st.stamps.append(stamp if spec.stamp == "header" else log_ns)
                if stamp is not None:
                    st.skews_ns.append(log_ns - stamp)
                st.values.append(np.asarray(value, dtype=np.float64))
                if st.names is None:
                    st.names = tuple(spec.names) if spec.names else tuple(names)
                    if len(st.names) != len(value):
                        raise ConversionError(f"{recipe.source}: {spec.key}: {len(st.names)} names for "
                                              f"{len(value)} values from {topic}")
        for st in streams:
            if st.spec.dtype == "category":
                st.names = (st.spec.key.rsplit(".", 1)[-1],)
                st.spec = StreamSpec(**{**st.spec.__dict__, "categories": tuple(categories[st.spec.key])})
        if first_ns is None:
            raise ConversionError(f"{path}: none of the recipe's topics has a message")
    return BagScan(path=path, streams=streams, images=images, intrinsics=intrinsics, markers=markers,
                   first_ns=first_ns, last_ns=last_ns, topics_in_bag=topics_in_bag, unused_messages=unused)


def _image_shape(msg, msgtype: str, kind: str, topic: str) -> tuple[int, ...]:
    from .decoders import decode_depth_mm, decode_rgb

    arr = decode_rgb(msg, msgtype, topic=topic) if kind == "rgb" else decode_depth_mm(msg, msgtype, topic=topic)
    return tuple(arr.shape)


# ------------------------------------------------------------------------------------------------ episodes
def episode_windows(scan: BagScan, recipe: Recipe) -> list[EpisodeWindow]:
    """How the bag splits into episodes (in the clock of the stamps; ranges are seconds from the bag start)."""
    split = recipe.episodes
    if split.split == "whole":
        return [EpisodeWindow()]
    if split.split == "time_ranges":
        return [EpisodeWindow(scan.first_ns + int(a * NS_PER_S), scan.first_ns + int(b * NS_PER_S))
                for a, b in split.time_ranges]
    windows, start = [], None
    for stamp, text in scan.markers:
        if text == split.marker_start:
            start = stamp
        elif text == split.marker_end and start is not None:
            windows.append(EpisodeWindow(start, stamp))
            start = None
    if not windows:
        raise ConversionError(f"{scan.path}: marker topic {split.marker_topic} has no "
                              f"{split.marker_start!r} ... {split.marker_end!r} pair: no episode to convert")
    return windows


@dataclass
class EpisodePlan:
    """The frames of one episode and, per stream, which sample each frame takes."""

    window: EpisodeWindow
    frames_ns: np.ndarray
    stream_index: dict[str, np.ndarray]
    image_index: dict[str, np.ndarray]
    report: dict[str, Any]


def plan_episode(scan: BagScan, recipe: Recipe, window: EpisodeWindow) -> EpisodePlan:
    timings = []
    for st in scan.streams:
        stamps = np.asarray(st.stamps, dtype=np.int64)
        check_monotonic(st.spec.key, st.spec.topic, stamps)
        timings.append(StreamTiming(st.spec.key, stamps, st.spec.max_age, st.spec.required))
    for img in scan.images:
        stamps = np.asarray(img.stamps, dtype=np.int64)
        check_monotonic(img.key, img.topic, stamps)
        timings.append(StreamTiming(img.key, stamps, img.max_age, img.required))
    try:
        lo, hi = valid_span([t for t in timings if t.stamps.size], window.start_ns, window.end_ns)
    except (AlignmentError, ValueError) as exc:
        raise ConversionError(f"{scan.path}: {exc}") from exc
    frames = frame_times(lo, hi, recipe.fps)
    if frames.size < 2:
        raise ConversionError(f"{scan.path}: the required streams overlap for {(hi - lo) / NS_PER_S:.3f} s only: "
                              "no episode to convert (check the topics' stamps and the recipe's max_age)")
    stream_index, image_index, streams_report = {}, {}, {}
    for t in timings:
        a = align(t, frames)
        streams_report[t.key] = a.report()
        (image_index if t.key.startswith(("observation.images.", "observation.depth.")) else stream_index)[t.key] = a.index
    bag_start = min(scan.first_ns, *(int(t.stamps[0]) for t in timings if t.stamps.size))
    report = {
        "start_s": round((frames[0] - bag_start) / NS_PER_S, 6),
        "end_s": round((frames[-1] - bag_start) / NS_PER_S, 6),
        "frames": int(frames.size),
        "first_frame_stamp_ns": int(frames[0]),
        "streams": streams_report,
    }
    return EpisodePlan(window, frames, stream_index, image_index, report)


# ------------------------------------------------------------------------------------------------ features
def dataset_features(scan: BagScan, recipe: Recipe) -> dict[str, dict]:
    """LeRobot feature specs for the recipe, shaped by what the bag holds."""
    from .depth import depth_feature

    feats: dict[str, dict] = {}
    for img in scan.images:
        if img.shape is None:
            continue
        if img.kind == "rgb":
            h, w, c = img.shape
            feats[img.key] = {"dtype": "video", "shape": (h, w, c), "names": ["height", "width", "channels"]}
        else:
            feats[img.key] = depth_feature(*img.shape)
    for st in scan.streams:
        if not st.values:
            if st.spec.required:
                raise ConversionError(f"{scan.path}: {st.spec.topic} has no usable message for {st.spec.key}")
            continue
        dim = len(st.values[0])
        if st.spec.dtype == "category":
            feats[st.spec.key] = {"dtype": "int64", "shape": (1,), "names": list(st.names)}
        else:
            feats[st.spec.key] = {"dtype": st.spec.dtype, "shape": (dim,), "names": list(st.names)}
    return feats


def _stream_matrix(st: _Stream, dtype: str) -> np.ndarray:
    np_dtype = np.int64 if dtype == "category" else np.dtype(dtype)
    return np.asarray(st.values, dtype=np.float64).astype(np_dtype)


# ------------------------------------------------------------------------------------------------ pass 2 + write
def write_bag_dataset(bag: Path, recipe: Recipe, root: Path, repo_id: str, *, vcodec: str = DEFAULT_VCODEC,
                      progress_position: int | None = 0, quiet: bool = False) -> dict[str, Any]:
    """Convert one bag into a fresh LeRobot dataset at `root` (which must not exist). Returns its provenance."""
    from .decoders import decode_depth_mm, decode_rgb
    from .depth import DepthHistogram, depth_frame_value, write_depth_stats
    from .reader import deserialize, opened_bag

    t0 = time.perf_counter()
    from concurrent.futures import ThreadPoolExecutor

    hasher = ThreadPoolExecutor(max_workers=1)  # hashing the bag overlaps the conversion (hashlib frees the GIL)
    digest = hasher.submit(sha256_of, bag)
    scan = scan_bag(bag, recipe)
    windows = episode_windows(scan, recipe)
    plans = [plan_episode(scan, recipe, w) for w in windows]
    features = dataset_features(scan, recipe)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # heavy (torch): only once the bag is known good

    matrices = {st.spec.key: _stream_matrix(st, st.spec.dtype) for st in scan.streams if st.spec.key in features}
    nan_fill = {k: (np.full(m.shape[1], np.nan, dtype=m.dtype) if m.dtype.kind == "f" else
                    np.full(m.shape[1], CATEGORY_UNKNOWN, dtype=m.dtype)) for k, m in matrices.items()}
    use_videos = any(f["dtype"] == "video" for f in features.values())
    has_depth = any(f["dtype"] == "image" for f in features.values())
    ds = LeRobotDataset.create(repo_id, recipe.fps, features, root=root, robot_type=recipe.robot_type,
                               use_videos=use_videos, vcodec=vcodec, streaming_encoding=use_videos,
                               image_writer_threads=DEPTH_WRITER_THREADS if has_depth else 0)
    images = [img for img in scan.images if img.key in features]
    histograms = {img.key: DepthHistogram() for img in images if img.kind == "depth"}
    total_frames = sum(p.frames_ns.size for p in plans)
    bar = _bar(total_frames, bag.name, progress_position, quiet)
    try:
        with opened_bag(bag, recipe.msg_definitions) as reader:
            for plan in plans:
                _write_episode(ds, reader, plan, images, matrices, nan_fill, recipe, bar, deserialize,
                               decode_rgb, decode_depth_mm, depth_frame_value, histograms)
        ds.finalize()
        write_depth_stats(root, histograms)
    finally:
        bar.close()
        hasher.shutdown(wait=True)
    elapsed = time.perf_counter() - t0
    return {
        "bag": bag.name,
        "path": str(bag.resolve()),
        "sha256": digest.result(),
        "size_bytes": sum(p.stat().st_size for p in bag.rglob("*") if p.is_file()) if bag.is_dir() else bag.stat().st_size,
        "topics": scan.topics_in_bag,
        "episodes": [p.report for p in plans],
        "skew": {**{st.spec.key: _skew_stats(st.skews_ns) for st in scan.streams},
                 **{img.key: _skew_stats(img.skews_ns) for img in scan.images}},
        "stamp_source": {**{st.spec.key: st.spec.stamp for st in scan.streams}, **{img.key: img.stamp for img in scan.images}},
        "cameras": scan.intrinsics,
        "categories": {st.spec.key: list(st.spec.categories or ()) for st in scan.streams if st.spec.dtype == "category"},
        "missing_optional_topics": sorted(s.topic for s in recipe.streams if not s.required and s.topic not in scan.topics_in_bag),
        "convert_seconds": round(elapsed, 3),
        "_depth_histograms": histograms,
    }


def _write_episode(ds, reader, plan: EpisodePlan, images, matrices, nan_fill, recipe: Recipe, bar, deserialize,
                   decode_rgb, decode_depth_mm, depth_frame_value, histograms) -> None:
    """Pass 2 for one episode: decode only the images some frame takes, in frame order, into add_frame."""
    frames = plan.frames_ns.size
    needed = {img.topic: plan.image_index[img.key] for img in images}
    by_topic = {img.topic: img for img in images}
    # per topic: message ordinal -> decoded image, kept only while a frame still needs it
    cache: dict[str, dict[int, np.ndarray]] = {t: {} for t in needed}
    wanted = {t: set(int(i) for i in idx if i >= 0) for t, idx in needed.items()}
    last_needed = {t: (int(idx.max()) if idx.size else -1) for t, idx in needed.items()}
    ordinal = {t: -1 for t in needed}
    frame = 0
    conns = [c for c in reader.connections if c.topic in needed]

    def ready(k: int) -> bool:
        return all(needed[t][k] < 0 or int(needed[t][k]) in cache[t] for t in needed)

    def emit(k: int) -> None:
        row: dict[str, Any] = {"task": recipe.task}
        for t, idx in needed.items():
            img = by_topic[t]
            i = int(idx[k])
            if i < 0:
                raise ConversionError(f"{img.topic}: no image at or before frame {k}")
            if img.kind == "rgb":
                row[img.key] = cache[t][i]
            else:
                histograms[img.key].add(cache[t][i])
                row[img.key] = depth_frame_value(cache[t][i])
        for key, m in matrices.items():
            i = int(plan.stream_index[key][k])
            row[key] = m[i] if i >= 0 else nan_fill[key]
        _wait_for_encoder(ds)
        ds.add_frame(row)
        bar.update(1)
        # free images no later frame uses
        for t, idx in needed.items():
            nxt = int(idx[k + 1]) if k + 1 < frames else 1 << 62
            for i in [i for i in cache[t] if i < nxt]:
                del cache[t][i]

    # no camera: nothing to decode (and rosbags reads every topic when given an empty connection list)
    for conn, _log_ns, raw in (reader.messages(connections=conns) if conns else ()):
        t = conn.topic
        ordinal[t] += 1
        n = ordinal[t]
        if n in wanted[t]:
            img = by_topic[t]
            msg = deserialize(reader, conn, raw)
            cache[t][n] = decode_rgb(msg, conn.msgtype, topic=t) if img.kind == "rgb" else decode_depth_mm(msg, conn.msgtype, topic=t)
        while frame < frames and ready(frame):
            emit(frame)
            frame += 1
        if frame >= frames and all(ordinal[x] >= last_needed[x] for x in needed):
            break
    while frame < frames and ready(frame):
        emit(frame)
        frame += 1
    if frame < frames:
        raise ConversionError(f"frames {frame}..{frames - 1} of an episode could not be assembled (images missing)")
    ds.save_episode()


def _wait_for_encoder(ds) -> None:
    """Back-pressure on LeRobot's streaming video encoder.

    LeRobot 0.4.4's StreamingVideoEncoder drops a frame (with a warning) when its queue is full, which suits a live
    camera but would silently lose data here: a converter reading from disk is faster than the encoder, so it waits
    until the queue has room instead."""
    encoder = getattr(ds, "_streaming_encoder", None)
    queues = getattr(encoder, "_frame_queues", None) or {}
    for q in queues.values():
        while q.full():
            time.sleep(ENCODER_POLL_S)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, name: str, position: int | None, quiet: bool):
    if quiet:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=f"convert {name}", unit="frame", position=position, leave=position in (None, 0),
                mininterval=0.5)


# ------------------------------------------------------------------------------------------------ many bags
@dataclass
class ConversionSummary:
    out: Path
    repo_id: str
    episodes: int
    frames: int
    features: dict[str, dict]
    provenance: dict[str, Any]
    seconds: float

    def lines(self) -> list[str]:
        out = [f"dataset: {self.out} (repo id {self.repo_id}, LeRobot v3.0)",
               f"{self.episodes} episode(s), {self.frames} frames at {self.provenance['fps']} fps, "
               f"converted in {self.seconds:.1f} s", "features:"]
        for key, ft in self.features.items():
            if key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
                continue
            names = ft.get("names")
            shown = "" if names is None or ft["dtype"] in ("video", "image") else f"  {list(names)[:8]}{' ...' if len(names) > 8 else ''}"
            out.append(f"  {key:34s} {ft['dtype']:8s} {tuple(ft['shape'])}{shown}")
        for bag in self.provenance["bags"]:
            for ep in bag["episodes"]:
                worst = max(((k, v["frames_stale"]) for k, v in ep["streams"].items()), key=lambda kv: kv[1], default=("", 0))
                note = f", most stale: {worst[0]} {worst[1]} frames" if worst[1] else ", no stale frames"
                out.append(f"  {bag['bag']}: {ep['frames']} frames from {ep['start_s']:.3f} s to {ep['end_s']:.3f} s{note}")
        return out


def _category_vocabularies(bags: list[Path], recipe: Recipe) -> Recipe:
    """Fix the vocabulary of category streams that do not list one, across all bags, so that an index means the
    same string in every episode of the dataset (strings are tiny: this pass reads only those topics)."""
    from .decoders import decode_string
    from .reader import deserialize, opened_bag

    open_specs = [s for s in recipe.streams if s.dtype == "category" and not s.categories]
    if not open_specs:
        return recipe
    vocab: dict[str, list[str]] = {s.key: [] for s in open_specs}
    for bag in bags:
        with opened_bag(bag, recipe.msg_definitions) as reader:
            topics = {s.topic for s in open_specs}
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                msg = deserialize(reader, conn, raw)
                for s in open_specs:
                    if s.topic == conn.topic:
                        text = decode_string(msg, s.field or "data")
                        if text not in vocab[s.key]:
                            vocab[s.key].append(text)
    streams = tuple(StreamSpec(**{**s.__dict__, "categories": tuple(vocab[s.key])}) if s.key in vocab else s
                    for s in recipe.streams)
    return Recipe(**{**recipe.__dict__, "streams": streams})


def _worker(args: tuple) -> dict[str, Any]:
    bag, recipe, root, repo_id, vcodec, position, quiet = args
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration at "info"; errors only
    import datasets

    datasets.disable_progress_bars()
    return write_bag_dataset(Path(bag), recipe, Path(root), repo_id, vcodec=vcodec, progress_position=position, quiet=quiet)


def default_repo_id(out: Path) -> str:
    return f"local/{out.name}"


def convert_bags(bags: list[Path], recipe: Recipe, out: Path, *, repo_id: str | None = None, workers: int = 1,
                 overwrite: bool = False, vcodec: str = DEFAULT_VCODEC, quiet: bool = False) -> ConversionSummary:
    """Convert `bags` (one episode each, or per the recipe's split) into one LeRobot dataset at `out`."""
    from .. import __version__
    from .reader import check_types, opened_bag

    t0 = time.perf_counter()
    out = Path(out)
    repo_id = repo_id or default_repo_id(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"output exists: {out} (pass --overwrite to replace it)")
    if not bags:
        raise ConversionError("no bag given")
    bags = [Path(b) for b in bags]
    for bag in bags:  # fail fast: every bag opens, has the required topics and known types, before any work
        with opened_bag(bag, recipe.msg_definitions) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            _resolve_topics(recipe, topics, bag)
            check_types(reader, recipe.topics() & set(topics))
    recipe = _category_vocabularies(bags, recipe)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        parts = [staging / f"bag_{i:04d}" for i in range(len(bags))]
        jobs = [(str(b), recipe, str(p), repo_id, vcodec, i, quiet) for i, (b, p) in enumerate(zip(bags, parts))]
        if workers > 1 and len(bags) > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=min(workers, len(bags)), mp_context=mp.get_context("spawn")) as pool:
                provenances = list(pool.map(_worker, jobs))
        else:
            provenances = [_worker(j) for j in jobs]
        final = staging / "dataset"
        if len(parts) == 1:
            parts[0].rename(final)
        else:
            from lerobot.datasets.aggregate import aggregate_datasets

            aggregate_datasets([repo_id] * len(parts), repo_id, roots=parts, aggr_root=final)
        provenance = {
            "tool": f"oneshot-lerobot {__version__}",
            "created_unix": round(time.time(), 3),
            "fps": recipe.fps,
            "task": recipe.task,
            "recipe": recipe.to_dict(),
            "recipe_source": recipe.source,
            "bags": [],
        }
        from .depth import DepthHistogram, write_depth_stats

        merged: dict[str, DepthHistogram] = {}
        for prov in provenances:
            for key, hist in prov.pop("_depth_histograms").items():
                merged.setdefault(key, DepthHistogram()).merge(hist)
        if len(parts) > 1:
            write_depth_stats(final, merged)
        episode_index = 0
        for prov in provenances:
            for ep in prov["episodes"]:
                ep["episode_index"] = episode_index
                episode_index += 1
            provenance["bags"].append(prov)
        provenance["cameras"] = {k: v for prov in provenances for k, v in prov["cameras"].items()}
        provenance["categories"] = {k: v for prov in provenances for k, v in prov["categories"].items()}
        (final / PROVENANCE_FILE).write_text(json.dumps(provenance, indent=1, default=_json_default))
        (final / RECIPE_COPY).write_text(recipe.to_yaml())
        info = json.loads((final / "meta" / "info.json").read_text())
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        final.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return ConversionSummary(out=out, repo_id=repo_id, episodes=info["total_episodes"], frames=info["total_frames"],
                             features=info["features"], provenance=provenance, seconds=time.perf_counter() - t0)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)
