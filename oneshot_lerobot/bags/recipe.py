"""Recipes: a YAML topic map that says how a rosbag becomes a LeRobot dataset.

A recipe names, per dataset feature, the topic, the field to read, the stamp to trust (`header` or `log`), how stale
a value may get before it is no longer held, and whether the stream is required; cameras with their camera_info;
the task string; the fps; and how a bag splits into episodes. Every key is checked: an unknown key or a wrong type
is an error that names the key (a typo must not silently drop a stream).

Example (the twin's Kinect cell ships as `oneshot_lerobot/resources/recipes/twin_kinect.yaml`):

    version: 1
    fps: 30
    task: Scoop steel balls from the source container and pour them into the target container.
    cameras:
      kinect:
        rgb:   {topic: /camera/rgb/image_raw, stamp: header, max_age: 0.1}
        depth: {topic: /camera/depth/image_raw, stamp: header, max_age: 0.1}
        info: /camera/rgb/camera_info
    streams:
      - key: observation.wrench
        topic: /wrist/ft
        field: wrench
        required: false
      - key: ground_truth.source_pose
        topic: /tf
        tf: {parent: world, child: source}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..constants import ACTION, DEFAULT_FPS, GROUND_TRUTH_PREFIX, image_key
from ..errors import OneShotError
from ..yaml_files import load_yaml

RECIPE_VERSION = 1
STAMP_SOURCES = ("header", "log")
SPLITS = ("whole", "time_ranges", "marker")
DTYPES = ("float32", "float64", "int64", "category")
DEFAULT_MAX_AGE = 0.1  # s a held value stays valid
POLICY_PREFIXES = ("observation.", ACTION)
# keys outside observation.* / action are kept for evaluation but never reach a policy
EVAL_ONLY_PREFIX = GROUND_TRUTH_PREFIX
SHIPPED_HINT = "shipped recipes are in oneshot_lerobot/resources/recipes/, e.g. twin_kinect.yaml"


class RecipeError(OneShotError, ValueError):
    """A recipe that does not parse or does not validate; the message names the file and the key."""


@dataclass(frozen=True)
class StreamSpec:
    """One dataset feature read from one topic."""

    key: str
    topic: str
    type: str | None = None  # expected message type, checked against the bag when given
    field: str = ""  # dotted path into the message ("" = the whole message)
    joints: tuple[str, ...] | None = None  # sensor_msgs/JointState: merge these joints by name, in this order
    tf: tuple[str, str] | None = None  # (parent, child) lookup in a tf2_msgs/TFMessage topic
    names: tuple[str, ...] | None = None  # feature names; default from the message layout
    dtype: str = "float32"
    categories: tuple[str, ...] | None = None  # for dtype "category": the vocabulary, in index order
    stamp: str = "header"
    max_age: float = DEFAULT_MAX_AGE
    required: bool = True


@dataclass(frozen=True)
class ImageStreamSpec:
    topic: str
    stamp: str = "header"
    max_age: float = DEFAULT_MAX_AGE


@dataclass(frozen=True)
class CameraSpec:
    name: str
    rgb: ImageStreamSpec | None = None
    depth: ImageStreamSpec | None = None
    info: str | None = None  # sensor_msgs/CameraInfo topic
    required: bool = True


@dataclass(frozen=True)
class EpisodeSplit:
    split: str = "whole"
    time_ranges: tuple[tuple[float, float], ...] = ()  # seconds from the bag's first message
    marker_topic: str | None = None  # std_msgs/String topic: an episode runs from `marker_start` to `marker_end`
    marker_start: str = "start"
    marker_end: str = "stop"


@dataclass(frozen=True)
class Recipe:
    fps: int
    task: str
    cameras: tuple[CameraSpec, ...] = ()
    streams: tuple[StreamSpec, ...] = ()
    episodes: EpisodeSplit = field(default_factory=EpisodeSplit)
    robot_type: str | None = None
    msg_definitions: tuple[str, ...] = ()  # .msg files for types the bag does not embed
    source: str = "<memory>"  # where it was read from, for messages

    def topics(self) -> set[str]:
        out = {s.topic for s in self.streams}
        for cam in self.cameras:
            out |= {t.topic for t in (cam.rgb, cam.depth) if t is not None}
            if cam.info:
                out.add(cam.info)
        if self.episodes.marker_topic:
            out.add(self.episodes.marker_topic)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The recipe as plain data (stored with every dataset it made)."""
        def stream(s: StreamSpec) -> dict[str, Any]:
            d: dict[str, Any] = {"key": s.key, "topic": s.topic}
            for name in ("type", "field", "names", "dtype", "categories", "stamp", "max_age", "required"):
                value = getattr(s, name)
                if value not in (None, "") or name in ("required",):
                    d[name] = list(value) if isinstance(value, tuple) else value
            if s.joints is not None:
                d["joints"] = list(s.joints)
            if s.tf is not None:
                d["tf"] = {"parent": s.tf[0], "child": s.tf[1]}
            return d

        def image(i: ImageStreamSpec | None):
            return None if i is None else {"topic": i.topic, "stamp": i.stamp, "max_age": i.max_age}

        cams = {}
        for c in self.cameras:
            cams[c.name] = {k: v for k, v in (("rgb", image(c.rgb)), ("depth", image(c.depth)), ("info", c.info),
                                               ("required", c.required)) if v is not None}
        ep: dict[str, Any] = {"split": self.episodes.split}
        if self.episodes.time_ranges:
            ep["time_ranges"] = [list(r) for r in self.episodes.time_ranges]
        if self.episodes.marker_topic:
            ep["marker"] = {"topic": self.episodes.marker_topic, "start": self.episodes.marker_start,
                            "end": self.episodes.marker_end}
        out: dict[str, Any] = {"version": RECIPE_VERSION, "fps": self.fps, "task": self.task}
        if self.robot_type:
            out["robot_type"] = self.robot_type
        out["episodes"] = ep
        if cams:
            out["cameras"] = cams
        if self.streams:
            out["streams"] = [stream(s) for s in self.streams]
        if self.msg_definitions:
            out["msg_definitions"] = list(self.msg_definitions)
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, width=120)


# ------------------------------------------------------------------------------------------------ parsing
class _Checker:
    """Walks the YAML with a path, so every error says exactly which key is wrong."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, what: str) -> RecipeError:
        return RecipeError(f"{self.source}: {where}: {what}")

    def mapping(self, value: Any, where: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a mapping, got {type(value).__name__}")
        unknown = set(value) - allowed
        if unknown:
            raise self.fail(where, f"unknown key {sorted(unknown)[0]!r} (allowed: {', '.join(sorted(allowed))})")
        missing = required - set(value)
        if missing:
            raise self.fail(where, f"missing key {sorted(missing)[0]!r}")
        return value

    def typed(self, value: Any, where: str, kind: type | tuple[type, ...], what: str) -> Any:
        if isinstance(value, bool) and kind in (int, float, (int, float)):
            raise self.fail(where, f"expected {what}, got a boolean")
        if not isinstance(value, kind):
            raise self.fail(where, f"expected {what}, got {type(value).__name__} {value!r}")
        return value

    def string(self, value: Any, where: str) -> str:
        return self.typed(value, where, str, "a string")

    def number(self, value: Any, where: str, *, positive: bool = False) -> float:
        v = float(self.typed(value, where, (int, float), "a number"))
        if positive and v <= 0:
            raise self.fail(where, f"must be > 0, got {v}")
        return v

    def choice(self, value: Any, where: str, choices: tuple[str, ...]) -> str:
        v = self.string(value, where)
        if v not in choices:
            raise self.fail(where, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def string_list(self, value: Any, where: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list of strings, got {type(value).__name__}")
        return tuple(self.string(v, f"{where}[{i}]") for i, v in enumerate(value))

    def boolean(self, value: Any, where: str) -> bool:
        return self.typed(value, where, bool, "true or false")


def parse_recipe(data: Any, source: str = "<memory>") -> Recipe:
    """Validate plain data (from YAML) into a Recipe."""
    c = _Checker(source)
    top = c.mapping(data, "recipe", {"version", "fps", "task", "robot_type", "episodes", "cameras", "streams",
                                      "msg_definitions"}, {"task"})
    version = top.get("version", RECIPE_VERSION)
    if version != RECIPE_VERSION:
        raise c.fail("version", f"this tool reads recipe version {RECIPE_VERSION}, got {version!r}")
    fps = top.get("fps", DEFAULT_FPS)
    if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
        raise c.fail("fps", f"expected a positive integer, got {fps!r}")
    task = c.string(top["task"], "task")
    robot_type = c.string(top["robot_type"], "robot_type") if "robot_type" in top else None
    episodes = _parse_episodes(c, top.get("episodes", {"split": "whole"}))
    cameras = tuple(_parse_camera(c, name, spec) for name, spec in c.mapping(top.get("cameras", {}), "cameras",
                                                                                 set(top.get("cameras", {}) or {})).items())
    streams_raw = top.get("streams", [])
    if not isinstance(streams_raw, list):
        raise c.fail("streams", f"expected a list, got {type(streams_raw).__name__}")
    streams = tuple(_parse_stream(c, i, s) for i, s in enumerate(streams_raw))
    keys = [s.key for s in streams] + [image_key(cam.name) for cam in cameras]
    dupes = {k for k in keys if keys.count(k) > 1}
    if dupes:
        raise c.fail("streams", f"feature {sorted(dupes)[0]!r} is defined twice")
    msg_defs = c.string_list(top["msg_definitions"], "msg_definitions") if "msg_definitions" in top else ()
    if not cameras and not streams:
        raise c.fail("recipe", "maps no camera and no stream: nothing to convert")
    return Recipe(fps=fps, task=task, cameras=cameras, streams=streams, episodes=episodes, robot_type=robot_type,
                  msg_definitions=msg_defs, source=source)


def _parse_episodes(c: _Checker, raw: Any) -> EpisodeSplit:
    m = c.mapping(raw, "episodes", {"split", "time_ranges", "marker"})
    split = c.choice(m.get("split", "whole"), "episodes.split", SPLITS)
    ranges: list[tuple[float, float]] = []
    if split == "time_ranges":
        raw_ranges = m.get("time_ranges")
        if not isinstance(raw_ranges, list) or not raw_ranges:
            raise c.fail("episodes.time_ranges", "split 'time_ranges' needs a non-empty list of [start, end] in s")
        for i, r in enumerate(raw_ranges):
            if not isinstance(r, list) or len(r) != 2:
                raise c.fail(f"episodes.time_ranges[{i}]", f"expected [start, end], got {r!r}")
            a, b = (c.number(v, f"episodes.time_ranges[{i}]") for v in r)
            if not b > a >= 0:
                raise c.fail(f"episodes.time_ranges[{i}]", f"need 0 <= start < end, got [{a}, {b}]")
            ranges.append((a, b))
    marker = None
    if split == "marker":
        mk = c.mapping(m.get("marker"), "episodes.marker", {"topic", "start", "end"}, {"topic"})
        marker = (c.string(mk["topic"], "episodes.marker.topic"), c.string(mk.get("start", "start"), "episodes.marker.start"),
                  c.string(mk.get("end", "stop"), "episodes.marker.end"))
    return EpisodeSplit(split=split, time_ranges=tuple(ranges), marker_topic=marker[0] if marker else None,
                        marker_start=marker[1] if marker else "start", marker_end=marker[2] if marker else "stop")


def _parse_image(c: _Checker, raw: Any, where: str) -> ImageStreamSpec:
    if isinstance(raw, str):
        return ImageStreamSpec(topic=raw)
    m = c.mapping(raw, where, {"topic", "stamp", "max_age"}, {"topic"})
    return ImageStreamSpec(topic=c.string(m["topic"], f"{where}.topic"),
                           stamp=c.choice(m.get("stamp", "header"), f"{where}.stamp", STAMP_SOURCES),
                           max_age=c.number(m.get("max_age", DEFAULT_MAX_AGE), f"{where}.max_age", positive=True))


def _parse_camera(c: _Checker, name: Any, raw: Any) -> CameraSpec:
    where = f"cameras.{name}"
    if not isinstance(name, str) or not name or "/" in name or "." in name:
        raise c.fail(where, "a camera name must be a non-empty string without '/' or '.'")
    m = c.mapping(raw, where, {"rgb", "depth", "info", "required"})
    rgb = _parse_image(c, m["rgb"], f"{where}.rgb") if "rgb" in m else None
    depth = _parse_image(c, m["depth"], f"{where}.depth") if "depth" in m else None
    if rgb is None and depth is None:
        raise c.fail(where, "needs an 'rgb' or a 'depth' stream")
    info = c.string(m["info"], f"{where}.info") if "info" in m else None
    required = c.boolean(m.get("required", True), f"{where}.required")
    return CameraSpec(name=name, rgb=rgb, depth=depth, info=info, required=required)


def _parse_stream(c: _Checker, i: int, raw: Any) -> StreamSpec:
    where = f"streams[{i}]"
    if isinstance(raw, dict) and isinstance(raw.get("key"), str):
        where = f"streams[{i}] ({raw['key']})"  # name the feature, so the user finds the entry
    m = c.mapping(raw, where, {"key", "topic", "type", "field", "joints", "tf", "names", "dtype", "categories",
                               "stamp", "max_age", "required"}, {"key", "topic"})
    key = c.string(m["key"], f"{where}.key")
    if "/" in key:
        raise c.fail(f"{where}.key", "feature keys may not contain '/' (LeRobot uses them as column names)")
    if key in ("timestamp", "frame_index", "episode_index", "index", "task_index", "task"):
        raise c.fail(f"{where}.key", f"{key!r} is a column LeRobot writes itself")
    if not (key.startswith(POLICY_PREFIXES) or key.startswith(EVAL_ONLY_PREFIX)):
        raise c.fail(f"{where}.key", f"start it with 'observation.', 'action' or '{EVAL_ONLY_PREFIX}' "
                                     "(ground truth the policy must never see)")
    tf = None
    if "tf" in m:
        t = c.mapping(m["tf"], f"{where}.tf", {"parent", "child"}, {"parent", "child"})
        tf = (c.string(t["parent"], f"{where}.tf.parent"), c.string(t["child"], f"{where}.tf.child"))
    dtype = c.choice(m.get("dtype", "float32"), f"{where}.dtype", DTYPES)
    categories = c.string_list(m["categories"], f"{where}.categories") if "categories" in m else None
    if categories is not None and dtype != "category":
        raise c.fail(f"{where}.categories", "only for dtype 'category'")
    return StreamSpec(
        key=key,
        topic=c.string(m["topic"], f"{where}.topic"),
        type=c.string(m["type"], f"{where}.type") if "type" in m else None,
        field=c.string(m.get("field", ""), f"{where}.field"),
        joints=c.string_list(m["joints"], f"{where}.joints") if "joints" in m else None,
        tf=tf,
        names=c.string_list(m["names"], f"{where}.names") if "names" in m else None,
        dtype=dtype,
        categories=categories,
        stamp=c.choice(m.get("stamp", "header"), f"{where}.stamp", STAMP_SOURCES),
        max_age=c.number(m.get("max_age", DEFAULT_MAX_AGE), f"{where}.max_age", positive=True),
        required=c.boolean(m.get("required", True), f"{where}.required"),
    )


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe file; `RecipeError` names the file and key on any problem."""
    p = Path(path)
    data = load_yaml(p, what="recipe", error=RecipeError, hint=SHIPPED_HINT)
    recipe = parse_recipe(data, str(p))
    # msg definition paths are relative to the recipe file
    if recipe.msg_definitions:
        resolved = tuple(str((p.parent / d).resolve()) if not Path(d).is_absolute() else d for d in recipe.msg_definitions)
        recipe = Recipe(**{**recipe.__dict__, "msg_definitions": resolved})
    return recipe
