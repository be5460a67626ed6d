"""rosbag(s) -> one LeRobot v3.0 dataset: orchestration, provenance, atomic output.

Each bag is converted in a single pass by `episode_writer.BagToDataset` (in its own process when there are
several, into a temporary single-bag dataset), and the parts are merged with LeRobot's `aggregate_datasets`.
Everything is written into a hidden temporary folder beside `--out` (`outputs.atomic_output`) and renamed into
place at the very end, so a failure or Ctrl-C leaves nothing half-written where the dataset should be. Bags are
checked up front (they open, have the required topics and known types, their streams' clocks agree) before any
heavy work starts.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any

from .._util import NullProgress, json_default
from ..constants import CONVERSION_FILE, RECIPE_COPY_FILE
from ..outputs import atomic_output, refuse_existing
from .clocks import PROBE_MESSAGES, BagClock, StreamClock, common_clock, header_offsets_s
from .episode_writer import ConversionError
from .provenance import ConversionSummary, card_lines, skew_stats
from .recipe import Recipe, StreamSpec

__all__ = ["ConversionError", "ConversionSummary", "convert_bags", "sha256_of", "write_bag_dataset"]

HASH_CHUNK = 8 * 1024 * 1024  # bytes read at a time while hashing a bag
DEFAULT_VCODEC = "libsvtav1"
TF_TYPE = "tf2_msgs/msg/TFMessage"
STATIC_TF_SUFFIX = "tf_static"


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


# ------------------------------------------------------------------------------------------------ checks up front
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
            raise ConversionError(
                f"{path}: topic {topic} carries {topics_in_bag[topic]}, the recipe expects {msgtype}"
            )


def _norm_type(t: str) -> str:
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def _require_some_stream(recipe: Recipe) -> None:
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


# ------------------------------------------------------------------------------------------------ one bag
def write_bag_dataset(
    bag: Path,
    recipe: Recipe,
    root: Path,
    repo_id: str,
    *,
    vcodec: str = DEFAULT_VCODEC,
    progress_position: int | None = 0,
    quiet: bool = False,
    clock: BagClock | None = None,
) -> dict[str, Any]:
    """Convert one bag into a fresh LeRobot dataset at `root` (which must not exist). Returns its provenance."""
    from concurrent.futures import ThreadPoolExecutor

    from ..dataset_io.writing import write_image_stats
    from .depth import write_depth_stats
    from .episode_writer import BagToDataset

    t0 = time.perf_counter()
    hasher = ThreadPoolExecutor(
        max_workers=1
    )  # hashing the bag overlaps the conversion (hashlib frees the GIL)
    digest = hasher.submit(sha256_of, bag)
    bar = _bar(bag.name, progress_position, quiet)
    try:
        writer = BagToDataset(bag, recipe, root, repo_id, vcodec=vcodec, progress=bar, clock=clock)
        writer.run()
        write_depth_stats(root, writer.histograms)
        write_image_stats(root, writer.image_stats)
        sha = digest.result()
    finally:
        bar.close()
        hasher.shutdown(wait=True)
    series = writer.series
    offset = writer.clock.offset_ns
    return {
        "bag": bag.name,
        "path": str(bag.resolve()),
        "sha256": sha,
        "size_bytes": (
            sum(p.stat().st_size for p in bag.rglob("*") if p.is_file())
            if bag.is_dir()
            else bag.stat().st_size
        ),
        "topics": writer.topics_in_bag,
        "clock": writer.clock.to_dict(),
        "episodes": writer.episodes,
        "skew": {s.key: skew_stats(s.skews_ns, offset) for s in series},
        "stamp_source": {s.key: s.stamp for s in series},
        "cameras": writer.intrinsics,
        "categories": {
            s.key: list(s.spec.categories or ())
            for s in series
            if s.spec is not None and s.spec.dtype == "category"
        },
        "missing_optional_topics": sorted(
            s.topic for s in recipe.streams if not s.required and s.topic not in writer.topics_in_bag
        ),
        "convert_seconds": round(time.perf_counter() - t0, 3),
        "_depth_histograms": writer.histograms,
        "_image_stats": writer.image_stats,
    }


def _bar(name: str, position: int | None, quiet: bool):
    """The bag's progress bar: frames written of the frames its span holds (set once the bag's index is read)."""
    if quiet:
        return NullProgress()
    from tqdm import tqdm

    return tqdm(
        desc=f"convert {name}", unit="frame", position=position, leave=position in (None, 0), mininterval=0.5
    )


# ------------------------------------------------------------------------------------------------ many bags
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
    streams = tuple(
        StreamSpec(**{**s.__dict__, "categories": tuple(vocab[s.key])}) if s.key in vocab else s
        for s in recipe.streams
    )
    return Recipe(**{**recipe.__dict__, "streams": streams})


def _worker(args: tuple) -> dict[str, Any]:
    bag, recipe, root, repo_id, vcodec, position, quiet, clock = args
    import os

    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration at "info"; errors only
    import datasets

    datasets.disable_progress_bars()
    return write_bag_dataset(
        Path(bag),
        recipe,
        Path(root),
        repo_id,
        vcodec=vcodec,
        progress_position=position,
        quiet=quiet,
        clock=clock,
    )


def default_repo_id(out: Path) -> str:
    return f"local/{out.name}"


def convert_bags(
    bags: list[Path],
    recipe: Recipe,
    out: Path,
    *,
    repo_id: str | None = None,
    workers: int = 1,
    overwrite: bool = False,
    vcodec: str = DEFAULT_VCODEC,
    quiet: bool = False,
) -> ConversionSummary:
    """Convert `bags` (one episode each, or per the recipe's split) into one LeRobot dataset at `out`."""
    from .. import __version__
    from ..dataset_io.writing import ImageStats, merge_datasets, write_dataset_card, write_image_stats
    from .depth import DepthHistogram, write_depth_stats
    from .reader import check_types, opened_bag

    t0 = time.perf_counter()
    out = Path(out)
    repo_id = repo_id or default_repo_id(out)
    refuse_existing(out, overwrite=overwrite, what="dataset")
    if not bags:
        raise ConversionError("no bag given")
    _require_some_stream(recipe)
    bags = [Path(b) for b in bags]
    clocks: list[BagClock] = []
    for bag in bags:  # fail fast: every bag opens, has the required topics, known types and one clock
        with opened_bag(bag, recipe.msg_definitions) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            _resolve_topics(recipe, topics, bag)
            check_types(reader, recipe.topics() & set(topics))
            clocks.append(probe_clocks(reader, recipe, bag))
    recipe = _category_vocabularies(bags, recipe)
    with atomic_output(out, overwrite=overwrite, what="dataset") as final:
        parts_dir = final.parent / "parts"  # inside the staging folder: removed with it
        parts_dir.mkdir()
        parts = [parts_dir / f"bag_{i:04d}" for i in range(len(bags))]
        jobs = [
            (str(b), recipe, str(p), repo_id, vcodec, i, quiet, c)
            for i, (b, p, c) in enumerate(zip(bags, parts, clocks))
        ]
        if workers > 1 and len(bags) > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(
                max_workers=min(workers, len(bags)), mp_context=mp.get_context("spawn")
            ) as pool:
                provenances = list(pool.map(_worker, jobs))
        else:
            provenances = [_worker(j) for j in jobs]
        if len(parts) == 1:
            parts[0].rename(final)
        else:
            merge_datasets(parts, final, repo_id, progress=not quiet)
        depth: dict[str, DepthHistogram] = {}
        images: dict[str, ImageStats] = {}
        for prov in provenances:
            for key, hist in prov.pop("_depth_histograms").items():
                depth.setdefault(key, DepthHistogram()).merge(hist)
            for key, stats in prov.pop("_image_stats").items():
                images.setdefault(key, ImageStats()).merge(stats)
        if len(parts) > 1:  # LeRobot's merge averages quantiles; the merged histograms are exact
            write_depth_stats(final, depth)
            write_image_stats(final, images)
        provenance = {
            "tool": f"oneshot-lerobot {__version__}",
            "created_unix": round(time.time(), 3),
            "fps": recipe.fps,
            "task": recipe.task,
            "recipe": recipe.to_dict(),
            "recipe_source": recipe.source,
            "bags": [],
        }
        episode_index = 0
        for prov in provenances:
            for ep in prov["episodes"]:
                ep["episode_index"] = episode_index
                episode_index += 1
            provenance["bags"].append(prov)
        provenance["cameras"] = {k: v for prov in provenances for k, v in prov["cameras"].items()}
        provenance["categories"] = {k: v for prov in provenances for k, v in prov["categories"].items()}
        (final / CONVERSION_FILE).write_text(json.dumps(provenance, indent=1, default=json_default))
        (final / RECIPE_COPY_FILE).write_text(recipe.to_yaml())
        write_dataset_card(
            final,
            repo_id=repo_id,
            provenance=card_lines(provenance),
            description=f"Task: {recipe.task}",
            tags=["rosbag"],
        )
        info = json.loads((final / "meta" / "info.json").read_text())
    return ConversionSummary(
        out=out,
        repo_id=repo_id,
        episodes=info["total_episodes"],
        frames=info["total_frames"],
        features=info["features"],
        provenance=provenance,
        seconds=time.perf_counter() - t0,
    )
