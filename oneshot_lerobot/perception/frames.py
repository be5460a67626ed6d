"""Read one episode's RGB-D frames from a LeRobot v3.0 dataset root, fast.

`LeRobotDataset[i]` decodes the video around each item (~15 ms a frame); perception walks an episode once, so this
reader decodes the episode's span of the video file in one pass with PyAV (the same decoder LeRobot's "pyav" backend
uses: frame i is bit-identical to `dataset[i]`) and decodes the depth PNGs from the data parquet with OpenCV (exact
millimetres packed into RGB, `bags/depth.py`, or a legacy 16-bit PNG: the same millimetres as
`depth_to_mm(dataset[i][depth_key])`). Frame i of the video is the one whose timestamp is nearest to
`from_timestamp + i / fps`, as LeRobot picks it. Only `observation.*` columns are read: perception never sees
`ground_truth.*`.

Where the files are comes from `dataset_io.reading` (LeRobot's own metadata): a folder that is not a dataset, a
missing episode or file is its `DatasetError`; what perception itself needs (an RGB-D camera) is a `PerceptionError`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bags.depth import PACKED_CHANNELS, depth_to_mm
from ..constants import OBS_DEPTH, OBS_IMAGES
from ..dataset_io.reading import episode_files, load_episode_table, open_metadata
from .errors import PerceptionError

RGB_PREFIX = f"{OBS_IMAGES}."
DEPTH_PREFIX = f"{OBS_DEPTH}."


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
    meta: Any = field(default=None, compare=False, repr=False)  # LeRobotDatasetMetadata, reused for the depth


def episode_source(root: str | Path, episode: int = 0, camera: str | None = None) -> EpisodeSource:
    """Resolve an episode's files; a dataset without RGB or without depth is a `PerceptionError`, a folder that is
    not a dataset (or lacks the episode or its files) a `dataset_io.reading.DatasetError`."""
    root = Path(root)
    meta = open_metadata(root)
    features = meta.features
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
    files = episode_files(meta, episode, rgb_key)
    return EpisodeSource(root=root, episode=episode, camera=camera, rgb_key=rgb_key, depth_key=depth_key,
                         fps=float(meta.fps), length=files.length, video_path=files.video_path,
                         from_timestamp=files.video_from_timestamp, data_paths=(files.data_path,),
                         dataset_from_index=files.dataset_from_index, meta=meta)


def iter_rgbd(src: EpisodeSource) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(frame index, RGB uint8 (H, W, 3), depth uint16 mm (H, W)) for every frame of the episode, in order."""
    depth_bytes = _depth_bytes(src)
    for i, rgb in _iter_video(src):
        yield i, rgb, _decode_depth(src, i, depth_bytes[i])


def iter_rgb(src: EpisodeSource) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, RGB uint8 (H, W, 3)) for every frame of the episode, without decoding the depth."""
    yield from _iter_video(src)


def iter_depth(src: EpisodeSource) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, depth uint16 mm (H, W)) for every frame of the episode, without decoding the video."""
    for i, raw in enumerate(_depth_bytes(src)):
        yield i, _decode_depth(src, i, raw)


def _decode_depth(src: EpisodeSource, i: int, raw: bytes | None) -> np.ndarray:
    """One depth PNG -> uint16 mm (H, W): a packed RGB frame (OpenCV decodes it as BGR) or a legacy 16-bit one."""
    import cv2

    image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED) if raw is not None else None
    if image is None:
        raise PerceptionError(f"{src.data_paths[0]}: frame {i}'s depth image does not decode")
    if image.ndim == 3 and image.shape[2] == PACKED_CHANNELS:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    try:
        return depth_to_mm(image)
    except ValueError as exc:
        raise PerceptionError(f"{src.data_paths[0]}: frame {i}'s depth image is not depth: {exc}") from None


def _depth_bytes(src: EpisodeSource) -> list[bytes | None]:
    table = load_episode_table(src.root, src.episode, [src.depth_key], meta=src.meta)
    out: list[bytes | None] = [None] * src.length
    for fi, cell in zip(table["frame_index"].tolist(), table[src.depth_key].tolist()):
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
