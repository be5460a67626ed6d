"""What `convert` checks in a bag before any heavy work: it opens, has the recipe's required topics with the types
the recipe expects, its streams' clocks agree, and which strings its open category streams carry.

These checks run per bag as a job of the one runner (`parallel.py`), so a folder of hundreds of bags is checked on
every worker at once, and a bad bag is refused (or, with `--skip-failed` / `--dry-run`, reported) before a single
frame is encoded.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .clocks import PROBE_MESSAGES, BagClock, StreamClock, common_clock, header_offsets_s
from .episode_writer import ConversionError
from .recipe import Recipe, StreamSpec

HASH_CHUNK = 8 * 1024 * 1024  # bytes read at a time while hashing a bag
TF_TYPE = "tf2_msgs/msg/TFMessage"
STATIC_TF_SUFFIX = "tf_static"


def sha256_of(path: Path) -> str:
    """Content hash of a bag file, or of a bag folder's files in name order."""
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(f.relative_to(path).as_posix().encode())
        with f.open("rb") as fh:
            while chunk := fh.read(HASH_CHUNK):
                h.update(chunk)
    return h.hexdigest()


def bag_size(path: Path) -> int:
    """Bytes of a bag file, or of every file of a bag folder."""
    path = Path(path)
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def resolve_topics(recipe: Recipe, topics_in_bag: dict[str, str], path: Path) -> None:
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
            raise ConversionError(
                f"{path}: topic {topic} carries {topics_in_bag[topic]}, the recipe expects {msgtype}"
            )


def _norm_type(t: str) -> str:
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def require_some_stream(recipe: Recipe) -> None:
    """Frames exist only where every required stream has data: a recipe with none required defines no frame."""
    if any(s.required for s in recipe.streams) or any(c.required for c in recipe.cameras):
        return
    keys = [s.key for s in recipe.streams] + [f"camera {c.name}" for c in recipe.cameras]
    raise ConversionError(
        f"{recipe.source}: the recipe marks no stream or camera required, so no frame is defined "
        f"(frames run where the required streams have data): set `required: true` on one of "
        f"{', '.join(keys)}"
    )


def _recipe_stamps(recipe: Recipe) -> list[tuple[str, str, str]]:
    """(key, topic, stamp) of every stream the recipe aligns (cameras' images included)."""
    out = [(s.key, s.topic, s.stamp) for s in recipe.streams]
    for cam in recipe.cameras:
        for kind, img in (("images", cam.rgb), ("depth", cam.depth)):
            if img is not None:
                out.append((f"observation.{kind}.{cam.name}", img.topic, img.stamp))
    return out


def probe_clocks(reader: Any, recipe: Recipe, bag: Path) -> BagClock:
    """The clock the recipe's streams share in `bag`, from the stamps of each topic's first PROBE_MESSAGES
    messages (header stamps; a TF message's transform stamps). Refuses (ConversionError, one line naming the
    streams and the fix) streams whose clocks disagree by more than `clocks.CLOCK_AGREEMENT_S`. Static TF is
    valid at every time and has no clock."""
    from .decoders import header_stamp_ns
    from .reader import deserialize
    from .tf import transform_stamps_ns

    conns = {c.topic: c for c in reader.connections if getattr(c, "msgcount", 1) > 0}
    offsets: dict[str, float | None] = {}
    clocks: list[StreamClock] = []
    for key, topic, stamp in _recipe_stamps(recipe):
        conn = conns.get(topic)
        if conn is None or topic.endswith(STATIC_TF_SUFFIX):
            continue
        if topic not in offsets:
            pairs: list[tuple[int, int | None]] = []
            for c, log_ns, raw in reader.messages(connections=[conn]):
                msg = deserialize(reader, c, raw)
                stamps = transform_stamps_ns(msg) if c.msgtype == TF_TYPE else [header_stamp_ns(msg)]
                pairs.append((log_ns, max((s for s in stamps if s), default=None)))
                if len(pairs) >= PROBE_MESSAGES:
                    break
            offsets[topic] = header_offsets_s(pairs)
        clocks.append(StreamClock(key, topic, stamp, offsets[topic]))
    clock, refusal = common_clock(bag, clocks)
    if refusal:
        raise ConversionError(refusal)
    return clock


def open_categories(recipe: Recipe) -> list[StreamSpec]:
    """Category streams whose vocabulary the recipe leaves open: fixed from the bags' strings."""
    return [s for s in recipe.streams if s.dtype == "category" and not s.categories]


def category_strings(reader: Any, recipe: Recipe) -> dict[str, list[str]]:
    """Per open category stream, the strings this bag carries in order of first appearance (strings are tiny:
    this reads only those topics)."""
    from .decoders import decode_string
    from .reader import deserialize

    specs = open_categories(recipe)
    seen: dict[str, list[str]] = {s.key: [] for s in specs}
    if not specs:
        return seen
    topics = {s.topic for s in specs}
    conns = [c for c in reader.connections if c.topic in topics]
    for conn, _, raw in reader.messages(connections=conns):
        msg = deserialize(reader, conn, raw)
        for s in specs:
            if s.topic == conn.topic:
                text = decode_string(msg, s.field or "data")
                if text not in seen[s.key]:
                    seen[s.key].append(text)
    return seen


def with_vocabularies(recipe: Recipe, vocabularies: list[dict[str, list[str]]]) -> Recipe:
    """The recipe with each open category stream's vocabulary fixed: the strings of `vocabularies` (an existing
    dataset's first, then each bag's, in bag order) in order of first appearance, so that an index means the same
    string in every episode of the dataset."""
    specs = open_categories(recipe)
    if not specs:
        return recipe
    vocab: dict[str, list[str]] = {s.key: [] for s in specs}
    for strings in vocabularies:
        for key, texts in strings.items():
            if key in vocab:
                vocab[key].extend(t for t in texts if t not in vocab[key])
    streams = tuple(
        StreamSpec(**{**s.__dict__, "categories": tuple(vocab[s.key])}) if s.key in vocab else s
        for s in recipe.streams
    )
    return Recipe(**{**recipe.__dict__, "streams": streams})


@dataclass
class BagCheck:
    """What the checks found in one bag: its clock and category strings, or why it cannot be converted."""

    bag: str
    ok: bool
    reason: str | None = None
    clock: BagClock | None = None
    categories: dict[str, list[str]] = field(default_factory=dict)
    sha256: str | None = None
    alignment: dict[str, Any] | None = None  # --dry-run: what the conversion would make of the bag


def check_bag(bag: Path, recipe: Recipe, *, hash_bag: bool = False) -> BagCheck:
    """Open the bag and run every check (raises ConversionError / BagReadError, one line, on the first that fails)."""
    from .reader import check_types, opened_bag

    with opened_bag(bag, recipe.msg_definitions) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        resolve_topics(recipe, topics, bag)
        check_types(reader, recipe.topics() & set(topics))
        clock = probe_clocks(reader, recipe, bag)
        categories = category_strings(reader, recipe)
    return BagCheck(str(bag), True, clock=clock, categories=categories,
                    sha256=sha256_of(bag) if hash_bag else None)
