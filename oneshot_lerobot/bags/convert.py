"""rosbag(s) -> one LeRobot v3.0 dataset: orchestration, provenance, atomic output.

Each bag is converted in a single pass by `episode_writer.BagToDataset` (in its own process when there are
several, into a temporary single-bag dataset), and the parts are merged with LeRobot's `aggregate_datasets`.
Everything is written into a hidden temporary folder beside `--out` and renamed into place at the very end, so a
failure or Ctrl-C leaves nothing half-written where the dataset should be. Bags are checked up front (they open,
have the required topics and known types) before any heavy work starts.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._util import NullProgress, json_default
from .episode_writer import ConversionError
from .recipe import Recipe, StreamSpec

__all__ = ["ConversionError", "ConversionSummary", "convert_bags", "sha256_of", "write_bag_dataset"]

HASH_CHUNK = 8 * 1024 * 1024
PROVENANCE_FILE = "meta/conversion.json"
RECIPE_COPY = "meta/recipe.yaml"
DEFAULT_VCODEC = "libsvtav1"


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


# ------------------------------------------------------------------------------------------------ one bag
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


def write_bag_dataset(bag: Path, recipe: Recipe, root: Path, repo_id: str, *, vcodec: str = DEFAULT_VCODEC,
                      progress_position: int | None = 0, quiet: bool = False) -> dict[str, Any]:
    """Convert one bag into a fresh LeRobot dataset at `root` (which must not exist). Returns its provenance."""
    from concurrent.futures import ThreadPoolExecutor

    from .depth import write_depth_stats
    from .episode_writer import BagToDataset

    t0 = time.perf_counter()
    hasher = ThreadPoolExecutor(max_workers=1)  # hashing the bag overlaps the conversion (hashlib frees the GIL)
    digest = hasher.submit(sha256_of, bag)
    bar = _bar(bag.name, progress_position, quiet)
    try:
        writer = BagToDataset(bag, recipe, root, repo_id, vcodec=vcodec, progress=bar)
        writer.run()
        write_depth_stats(root, writer.histograms)
        sha = digest.result()
    finally:
        bar.close()
        hasher.shutdown(wait=True)
    series = writer.series
    return {
        "bag": bag.name,
        "path": str(bag.resolve()),
        "sha256": sha,
        "size_bytes": sum(p.stat().st_size for p in bag.rglob("*") if p.is_file()) if bag.is_dir() else bag.stat().st_size,
        "topics": writer.topics_in_bag,
        "episodes": writer.episodes,
        "skew": {s.key: _skew_stats(s.skews_ns) for s in series},
        "stamp_source": {s.key: s.stamp for s in series},
        "cameras": writer.intrinsics,
        "categories": {s.key: list(s.spec.categories or ()) for s in series if s.spec is not None and s.spec.dtype == "category"},
        "missing_optional_topics": sorted(s.topic for s in recipe.streams if not s.required and s.topic not in writer.topics_in_bag),
        "convert_seconds": round(time.perf_counter() - t0, 3),
        "_depth_histograms": writer.histograms,
    }


def _bar(name: str, position: int | None, quiet: bool):
    if quiet:
        return NullProgress()
    from tqdm import tqdm

    return tqdm(desc=f"convert {name}", unit="frame", position=position, leave=position in (None, 0), mininterval=0.5)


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
        (final / PROVENANCE_FILE).write_text(json.dumps(provenance, indent=1, default=json_default))
        (final / RECIPE_COPY).write_text(recipe.to_yaml())
        info = json.loads((final / "meta" / "info.json").read_text())
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        final.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return ConversionSummary(out=out, repo_id=repo_id, episodes=info["total_episodes"], frames=info["total_frames"],
                             features=info["features"], provenance=provenance, seconds=time.perf_counter() - t0)


