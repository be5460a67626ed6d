"""A starting recipe from inspected bags: `suggest_recipe` maps image, joint, wrench, pose, number, /tf and string
topics onto dataset features, and `write_recipe` writes it for the user to edit.

The suggestion converts as it is (`oneshot convert --recipe` with no edit): at least one stream is required (frames
run where the required streams have data), and stamps are chosen so that no two streams are aligned on clocks that
disagree (a topic whose header clock is not the log clock is aligned on log time beside log-time streams).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from ..constants import DEFAULT_FPS, POSE_XYZW_NAMES, image_key
from ..errors import OneShotError
from ..outputs import atomic_output
from .clocks import agree, on_log_clock
from .recipe import DEFAULT_MAX_AGE, CameraSpec, ImageStreamSpec, Recipe, StreamSpec
from .report import (
    ARRAY_TYPES,
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    JOINT_STATE,
    SCALAR_TYPES,
    STRING,
    TF_MESSAGE,
    WRENCH,
    WRENCH_STAMPED,
    BagReport,
    TopicReport,
)

__all__ = ["SuggestionError", "suggest_recipe", "write_recipe"]

HELD_PERIODS: Final = 3.0  # suggested max_age: this many periods (at least DEFAULT_MAX_AGE)
DEFAULT_TASK: Final = "TODO: describe the task in one sentence"

POSE_NAMES: Final = POSE_XYZW_NAMES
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


class SuggestionError(OneShotError, ValueError):
    """Nothing in the inspected bags maps onto a dataset feature."""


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
    images = [
        m
        for m in merged
        if m.msgtype in (IMAGE, COMPRESSED_IMAGE) and m.deserializable and any(r.count for r in m.reports)
    ]
    raw_topics = {m.topic for m in images if m.msgtype == IMAGE}
    # the same stream in two transports: keep the raw one
    images = [
        m for m in images if not (m.msgtype == COMPRESSED_IMAGE and _strip_transport(m.topic) in raw_topics)
    ]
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
            return ImageStreamSpec(
                topic=m.topic, stamp="header" if m.has_header else "log", max_age=_max_age(m.rate)
            )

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
        cameras.append(
            CameraSpec(name=name, rgb=spec(rgb), depth=spec(depth), info=info, required=present_everywhere)
        )
    return cameras


def suggest_recipe(
    reports: Sequence[BagReport], *, fps: int = DEFAULT_FPS, task: str | None = None
) -> Recipe:
    """A starting recipe from one or more inspected bags (of the same setup): cameras from the image topics,
    observation streams from joint states, wrenches, poses and std_msgs numbers, ground truth from /tf edges and
    std_msgs/String topics. It converts as it is: at least one stream is required, and no stream is aligned on a
    clock that disagrees with the others' (`_clock_safe`). Raises `SuggestionError` when nothing in the bags maps
    onto a feature."""
    reports = list(reports)
    if not reports:
        raise ValueError("suggest_recipe needs at least one bag report")
    n_bags = len(reports)
    merged = _merge(reports)
    cameras = _suggest_cameras(merged, n_bags)

    keys: set[str] = {image_key(c.name) for c in cameras}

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
        return sorted(
            ms,
            key=lambda m: (
                m.n_bags != n_bags,
                any(r.n_gaps for r in m.reports),
                -(len(m.union("joint_names"))),
                -(m.rate or 0.0),
                m.topic,
            ),
        )

    for m in primary_first([m for m in usable if m.msgtype == JOINT_STATE]):
        joints = m.union("joint_names")
        if not joints:
            continue
        name = "state" if not any(s.key == "observation.state" for s in observations) else _slug(m.topic)
        observations.append(
            StreamSpec(
                key=key_for("observation.", name),
                topic=m.topic,
                type=m.msgtype,
                field="position",
                joints=joints,
                names=joints,
                stamp=stamp(m),
                max_age=_max_age(m.rate),
            )
        )
    for m in primary_first([m for m in usable if m.msgtype in (WRENCH_STAMPED, WRENCH)]):
        name = "wrench" if "observation.wrench" not in keys else _slug(m.topic)
        observations.append(
            StreamSpec(
                key=key_for("observation.", name),
                topic=m.topic,
                type=m.msgtype,
                field="wrench" if m.msgtype == WRENCH_STAMPED else "",
                names=WRENCH_NAMES,
                stamp=stamp(m),
                max_age=_max_age(m.rate),
            )
        )
    for m in usable:
        if m.msgtype in GEOMETRY_STREAMS:
            fld, names = GEOMETRY_STREAMS[m.msgtype]
            observations.append(
                StreamSpec(
                    key=key_for("observation.", _slug(m.topic)),
                    topic=m.topic,
                    type=m.msgtype,
                    field=fld,
                    names=names,
                    stamp=stamp(m),
                    max_age=_max_age(m.rate),
                )
            )
        elif m.msgtype in SCALAR_TYPES:
            name = _slug(m.topic)
            observations.append(
                StreamSpec(
                    key=key_for("observation.", name),
                    topic=m.topic,
                    type=m.msgtype,
                    field="data",
                    names=(name,),
                    dtype=SCALAR_TYPES[m.msgtype],
                    stamp=stamp(m),
                    max_age=_max_age(m.rate),
                )
            )
        elif m.msgtype in ARRAY_TYPES:
            name = _slug(m.topic)
            lengths = {r.array_length for r in m.reports if r.array_length is not None}
            names = tuple(f"{name}_{i}" for i in range(lengths.pop())) if len(lengths) == 1 else None
            observations.append(
                StreamSpec(
                    key=key_for("observation.", name),
                    topic=m.topic,
                    type=m.msgtype,
                    field="data",
                    names=names or None,
                    dtype=ARRAY_TYPES[m.msgtype],
                    stamp=stamp(m),
                    max_age=_max_age(m.rate),
                )
            )
    # ground truth: dynamic TF edges and string topics (phases, labels)
    for m in (m for m in usable if m.msgtype == TF_MESSAGE):
        static = _segments(m.topic)[-1:] == ["tf_static"] or any(r.latched for r in m.reports)
        if static:
            continue
        for parent, child in m.union("tf_edges"):
            truth.append(
                StreamSpec(
                    key=key_for("ground_truth.", _slug(child)),
                    topic=m.topic,
                    type=m.msgtype,
                    tf=(parent, child),
                    names=POSE_NAMES,
                    stamp="header",
                    max_age=_max_age(m.rate),
                    required=False,
                )
            )
    for m in (m for m in usable if m.msgtype == STRING):
        if any(r.categories_truncated for r in m.reports):
            continue  # free text, not a category
        categories = m.union("categories")
        if not categories:
            continue
        truth.append(
            StreamSpec(
                key=key_for("ground_truth.", _slug(m.topic)),
                topic=m.topic,
                type=m.msgtype,
                field="data",
                dtype="category",
                categories=categories,
                stamp="log",
                max_age=_max_age(m.rate),
                required=False,
            )
        )

    observations = [
        dataclasses.replace(s, required=i == 0 and everywhere.get(s.topic, False))
        for i, s in enumerate(observations)
    ]
    if not cameras and not observations and not truth:
        names = ", ".join(str(r.path) for r in reports)
        raise SuggestionError(
            f"nothing in {names} maps onto a dataset feature (no readable image, joint state, "
            "wrench, pose, number, tf or string topic)"
        )
    streams = _some_required(cameras, observations + truth, everywhere)
    cameras, streams = _clock_safe(cameras, streams, reports)
    msg_defs = tuple(dict.fromkeys(d for r in reports for d in r.msg_definitions))
    return Recipe(
        fps=int(fps),
        task=task if task is not None else DEFAULT_TASK,
        cameras=tuple(cameras),
        streams=tuple(streams),
        msg_definitions=msg_defs,
    )


def _some_required(
    cameras: Sequence[CameraSpec], streams: list[StreamSpec], everywhere: dict[str, bool]
) -> list[StreamSpec]:
    """Frames run where every required stream has data, so a recipe needs one: when no camera and no
    observation is required (a bag of /tf only, or of strings), the first stream found in every bag becomes it."""
    if any(c.required for c in cameras) or any(s.required for s in streams) or not streams:
        return streams
    pick = next((i for i, s in enumerate(streams) if everywhere.get(s.topic, False)), 0)
    return [dataclasses.replace(s, required=True) if i == pick else s for i, s in enumerate(streams)]


def _clock_safe(
    cameras: list[CameraSpec], streams: list[StreamSpec], reports: Sequence[BagReport]
) -> tuple[list[CameraSpec], list[StreamSpec]]:
    """Stamps that `convert` accepts: a stream keeps `stamp: header` when its stamps are on the log clock in every
    bag, or when every stream of the recipe is header-stamped and, per bag, all on one clock (e.g. simulation
    time); otherwise its stamps are on another clock than the rest and it is aligned on log time."""
    offsets: dict[
        str, list[float | None]
    ] = {}  # topic -> offset per bag (None: not in that bag, or no stamps)
    for i, rep in enumerate(reports):
        for t in rep.topics:
            offsets.setdefault(t.topic, [None] * len(reports))[i] = t.clock_offset_s
    topics = [s.topic for s in streams if s.stamp == "header"]
    topics += [
        img.topic for c in cameras for img in (c.rgb, c.depth) if img is not None and img.stamp == "header"
    ]
    foreign = {t for t in topics if any(o is not None and not on_log_clock(o) for o in offsets.get(t, ()))}
    if not foreign:
        return cameras, streams
    every_header = all(s.stamp == "header" for s in streams) and all(
        img.stamp == "header" for c in cameras for img in (c.rgb, c.depth) if img is not None
    )
    one_clock_per_bag = all(
        agree(o for t in topics if (o := offsets.get(t, [None] * len(reports))[i]) is not None)
        for i in range(len(reports))
    )
    if every_header and one_clock_per_bag and foreign == set(topics):
        return cameras, streams  # all on one header clock (simulation time): align on it
    to_log = (
        foreign  # beside log-time streams (or on clocks that disagree): on log time, the one common clock
    )

    def image(img: ImageStreamSpec | None) -> ImageStreamSpec | None:
        return dataclasses.replace(img, stamp="log") if img is not None and img.topic in to_log else img

    cameras = [dataclasses.replace(c, rgb=image(c.rgb), depth=image(c.depth)) for c in cameras]
    streams = [dataclasses.replace(s, stamp="log") if s.topic in to_log else s for s in streams]
    return cameras, streams


def write_recipe(
    recipe: Recipe, path: str | Path, reports: Sequence[BagReport] = (), *, overwrite: bool = False
) -> Path:
    """Write ``recipe`` as YAML with a comment naming the bags it was suggested from; refuses an existing file
    (`OutputExistsError`) unless ``overwrite``. The file appears complete or not at all (`atomic_output`)."""
    path = Path(path)
    bags = ", ".join(str(r.path) for r in reports) or "<no bags>"
    text = f"# suggested by oneshot inspect from {bags}; edit freely\n" + recipe.to_yaml()
    with atomic_output(path, overwrite=overwrite, what="recipe") as staged:
        staged.write_text(text)
    return path
