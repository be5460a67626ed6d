"""Read one episode's RGB-D frames from a LeRobot v3.0 dataset root, fast and without torch.

`LeRobotDataset[i]` decodes the video around each item (~15 ms a frame); perception walks an episode once, so this
reader decodes the episode's span of the video file in one pass with PyAV (the same decoder LeRobot's "pyav" backend
uses: frame i is bit-identical to `dataset[i]`) and decodes the 16-bit depth PNGs from the data parquet (the same
millimetres as `depth_to_mm(dataset[i][depth_key])`). Frame i of the video is the one whose timestamp is nearest to
`from_timestamp + i / fps`, as LeRobot picks it. Only `observation.*` columns are read: perception never sees
`ground_truth.*`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import PerceptionError

RGB_PREFIX = "observation.images."
DEPTH_PREFIX = "observation.depth."


@dataclass(frozen=True)
class EpisodeSource:
    """Where one episode's RGB and depth live inside a dataset root."""

    root: Path
    episode: int
    camera: str
    rgb_key: str
    depth_key: str
    fps: float
    length: int
    video_path: Path
    from_timestamp: float
    data_paths: tuple[Path, ...]
    dataset_from_index: int


def episode_source(root: str | Path, episode: int = 0, camera: str | None = None) -> EpisodeSource:
    """Resolve an episode's files; a dataset without RGB or without depth is a `PerceptionError`."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise PerceptionError(f"{root}: not a LeRobot dataset root (no meta/info.json)")
    info = json.loads(info_path.read_text())
    features = info.get("features", {})
    rgb = {k[len(RGB_PREFIX):] for k, v in features.items() if k.startswith(RGB_PREFIX) and v.get("dtype") in ("video", "image")}
    depth = {k[len(DEPTH_PREFIX):] for k in features if k.startswith(DEPTH_PREFIX)}
    listing = ", ".join(sorted(features)) or "none"
    if not depth:
        raise PerceptionError(f"{root}: the dataset has no depth feature (observation.depth.<camera>; it has {listing}): "
                              "perception needs RGB-D, convert with a recipe whose camera has a `depth:` stream")
    if not rgb:
        raise PerceptionError(f"{root}: the dataset has no RGB feature (observation.images.<camera>; it has {listing}): "
                              "perception needs RGB-D, convert with a recipe whose camera has an `rgb:` stream")
    both = sorted(rgb & depth)
    if camera is None:
        if not both:
            raise PerceptionError(f"{root}: no camera has both RGB ({', '.join(sorted(rgb))}) and depth "
                                  f"({', '.join(sorted(depth))})")
        if len(both) > 1:
            raise PerceptionError(f"{root}: several RGB-D cameras ({', '.join(both)}): say which one")
        camera = both[0]
    elif camera not in both:
        raise PerceptionError(f"{root}: camera {camera!r} has no RGB-D pair (RGB-D cameras: {', '.join(both) or 'none'})")
    rgb_key, depth_key = RGB_PREFIX + camera, DEPTH_PREFIX + camera
    if features[rgb_key].get("dtype") != "video":
        raise PerceptionError(f"{root}: {rgb_key} is stored as {features[rgb_key].get('dtype')!r}; this reader needs video")
    row = _episode_row(root, episode, rgb_key)
    fps = float(info.get("fps", 30))
    video_path = root / info["video_path"].format(video_key=rgb_key, chunk_index=int(row[f"videos/{rgb_key}/chunk_index"]),
                                                  file_index=int(row[f"videos/{rgb_key}/file_index"]))
    data_path = root / info["data_path"].format(chunk_index=int(row["data/chunk_index"]),
                                                file_index=int(row["data/file_index"]))
    for p in (video_path, data_path):
        if not p.is_file():
            raise PerceptionError(f"{root}: episode {episode}'s file {p.relative_to(root)} is missing")
    return EpisodeSource(root=root, episode=episode, camera=camera, rgb_key=rgb_key, depth_key=depth_key, fps=fps,
                         length=int(row["length"]), video_path=video_path,
                         from_timestamp=float(row[f"videos/{rgb_key}/from_timestamp"]), data_paths=(data_path,),
                         dataset_from_index=int(row["dataset_from_index"]))


def _episode_row(root: Path, episode: int, rgb_key: str) -> dict:
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise PerceptionError(f"{root}: no episode metadata (meta/episodes/*/*.parquet)")
    wanted = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
              f"videos/{rgb_key}/chunk_index", f"videos/{rgb_key}/file_index", f"videos/{rgb_key}/from_timestamp"]
    seen: list[int] = []
    for f in files:
        table = pq.read_table(f, columns=[c for c in wanted if c in pq.read_schema(f).names])
        for row in table.to_pylist():
            if int(row["episode_index"]) == episode:
                missing = [c for c in wanted if c not in row]
                if missing:
                    raise PerceptionError(f"{f}: episode metadata lacks {missing[0]}")
                return row
            seen.append(int(row["episode_index"]))
    raise PerceptionError(f"{root}: no episode {episode} (episodes: {_ranges(seen)})")


def _ranges(values: list[int]) -> str:
    if not values:
        return "none"
    v = sorted(set(values))
    return f"{v[0]}..{v[-1]}" if v == list(range(v[0], v[-1] + 1)) else ", ".join(map(str, v))


def iter_rgbd(src: EpisodeSource) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(frame index, RGB uint8 (H, W, 3), depth uint16 mm (H, W)) for every frame of the episode, in order."""
    import cv2

    depth_bytes = _depth_bytes(src)
    for i, rgb in _iter_video(src):
        raw = depth_bytes[i]
        depth = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED) if raw is not None else None
        if depth is None:
            raise PerceptionError(f"{src.data_paths[0]}: frame {i}'s depth image does not decode")
        if depth.dtype != np.uint16:
            depth = depth.astype(np.uint16)
        yield i, rgb, depth


def _depth_bytes(src: EpisodeSource) -> list[bytes | None]:
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    table = pq.read_table(src.data_paths[0], columns=[src.depth_key, "episode_index", "frame_index"])
    table = table.filter(pc.equal(table.column("episode_index"), src.episode))
    out: list[bytes | None] = [None] * src.length
    frames = table.column("frame_index").to_pylist()
    cells = table.column(src.depth_key).to_pylist()
    for fi, cell in zip(frames, cells):
        if 0 <= fi < src.length:
            out[fi] = cell.get("bytes") if isinstance(cell, dict) else cell
    missing = [i for i, b in enumerate(out) if b is None]
    if missing:
        raise PerceptionError(f"{src.data_paths[0]}: episode {src.episode} has no depth for frame {missing[0]} "
                              f"({len(missing)} of {src.length} frames lack it)")
    return out


def _iter_video(src: EpisodeSource) -> Iterator[tuple[int, np.ndarray]]:
    import av

    expected = 0
    with av.open(str(src.video_path)) as container:
        stream = container.streams.video[0]
        t0 = src.from_timestamp
        if t0 > 0:
            container.seek(int(t0 / stream.time_base), stream=stream, backward=True, any_frame=False)
        half = 0.5 / src.fps
        for frame in container.decode(stream):
            t = float(frame.time) - t0
            if t < -half:
                continue
            i = int(round(t * src.fps))
            if i >= src.length:
                break
            if abs(t - i / src.fps) > half:
                continue
            if i < expected:
                continue
            if i > expected:
                raise PerceptionError(f"{src.video_path}: episode {src.episode} has no video frame {expected} "
                                      f"(next decoded frame is {i})")
            yield i, frame.to_ndarray(format="rgb24")
            expected += 1
    if expected < src.length:
        raise PerceptionError(f"{src.video_path}: episode {src.episode} has {src.length} frames but the video ends "
                              f"after {expected}")
