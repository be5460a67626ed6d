"""Lossless depth in a LeRobot dataset: exact millimetres packed into an 8-bit RGB PNG image. The one home of the codec.

Why RGB: LeRobot 0.4.4's tools expect every image feature to come back from `LeRobotDataset[i]` as float32
(3, H, W) in [0, 1] (`lerobot-dataset-viz` asserts it, training's image transforms assume it); a 16-bit PNG
(PIL mode "I;16", the earlier format "png16") comes back as int16 and stops them. Depth through LeRobot's video path
keeps only 8 bits, which is why other converters lose depth. So a depth frame is stored as a feature of dtype
"image", shape (H, W, 3), a lossless RGB PNG inside the data parquet, with
  R = mm >> 8,  G = mm & 0xFF,  B = min(mm >> 4, 255)
B is a coarse preview (16 mm a level, saturating at 4.08 m) so that a viewer shows a recognisable depth picture; it
is ignored when decoding. `LeRobotDataset[i]` gives byte / 255 per channel, so
  mm = 256 * round(255 * R) + round(255 * G),  0 = no reading;
`depth_to_mm` does this (and reads the legacy single-channel 16-bit frames of older datasets too). The feature's
`info` in meta/info.json says so (`depth_feature`). The same packing carries depth through `lerobot-eval`
(`policies/oneshot/processor_oneshot.py`).

Statistics: meta/stats.json describes what LeRobotDataset returns, the packed image per channel in [0, 1], as
LeRobot's own image statistics are shaped ((3, 1, 1)). `DepthHistogram` accumulates an exact histogram of
millimetres while writing; `write_depth_stats` writes, after `finalize()`, both the exact per-channel statistics of
the packed image (derived from that histogram: each channel is a function of mm) into meta/stats.json and the exact
millimetre statistics into the feature's `info["stats_mm"]` in meta/info.json.

numpy only at import (the robot side and worker processes import this; `dataset_io.writing` is numpy only too).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np

from ..dataset_io.writing import STATS_MM_KEY  # noqa: F401  (re-exported: where the mm statistics live in `info`)

UINT16_VALUES: Final = 1 << 16
BYTE_BITS: Final = 8
BYTE_LEVELS: Final = 1 << BYTE_BITS  # 256: the weight of the high byte
BYTE_MAX: Final = BYTE_LEVELS - 1  # 255: LeRobot returns image bytes as byte / 255
PREVIEW_SHIFT: Final = 4  # B = mm >> 4: 16 mm a level, 0..4.08 m visible
PACKED_CHANNELS: Final = 3
HI, LO = 0, 1  # channel indices of the high and low byte (R, G); channel 2 (B) is the preview
NO_DEPTH: Final = 0  # mm value meaning "no reading" (the ROS convention)

DEPTH_ENCODING: Final = "rgb_packed_mm"
LEGACY_ENCODING: Final = "png16"  # datasets written before: (H, W, 1) 16-bit PNG, int16 from LeRobotDataset
DEPTH_DECODE: Final = ("mm = 256 * round(255 * R) + round(255 * G), with R, G, B in [0, 1] as LeRobotDataset returns "
                       "them (B = min(mm >> 4, 255) / 255 is a preview, ignored); from bytes: mm = 256 * R + G")

STATS_STRIDE: Final = 4  # every 4th pixel of every 4th row: 1/16 of the pixels, ~20x cheaper than all of them
QUANTILES: Final = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


# ------------------------------------------------------------------------------------------------ the feature
def depth_feature(height: int, width: int) -> dict:
    """The LeRobot feature spec for a depth camera: a packed RGB image, its encoding declared in `info`."""
    return {"dtype": "image", "shape": (height, width, PACKED_CHANNELS), "names": ["height", "width", "channels"],
            "info": {"unit": "mm", "encoding": DEPTH_ENCODING, "decode": DEPTH_DECODE, "invalid": NO_DEPTH}}


def is_packed_depth(feature: dict) -> bool:
    """Whether a feature spec (from meta/info.json) is depth stored with this module's packing."""
    return (feature.get("info") or {}).get("encoding") == DEPTH_ENCODING


# ------------------------------------------------------------------------------------------------ the codec
def pack_depth(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres (H, W) -> uint8 (H, W, 3): high byte, low byte, preview (lossless; see the module doc)."""
    d = np.asarray(depth_mm, dtype=np.uint16)
    out = np.empty(d.shape + (PACKED_CHANNELS,), dtype=np.uint8)
    out[..., HI] = d >> BYTE_BITS
    out[..., LO] = d & BYTE_MAX
    out[..., 2] = np.minimum(d >> PREVIEW_SHIFT, BYTE_MAX)
    return out


def depth_frame_value(depth_mm: np.ndarray):
    """What `add_frame` takes for a depth feature: the packed frame as an RGB PIL image (a numpy array of 3 rows
    would be read channel-first by LeRobot's image writer; a PIL image is unambiguous)."""
    import PIL.Image

    return PIL.Image.fromarray(pack_depth(depth_mm), mode="RGB")


def depth_to_mm(value: Any) -> np.ndarray:
    """One depth frame back to uint16 millimetres (H, W), from any of:
    - a `LeRobotDataset` item: torch (or numpy) float (3, H, W) in [0, 1] (channel-last (H, W, 3) works too);
    - packed bytes: uint8 (H, W, 3) (RGB order) or (3, H, W);
    - a legacy single-channel frame in mm: int16 (as LeRobot returned the old 16-bit PNGs), uint16, another integer
      or float type, (1, H, W) or (H, W)."""
    arr = value.detach().cpu().numpy() if hasattr(value, "detach") else np.asarray(value)
    if arr.ndim == 3 and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim == 2:
        return _single_channel_mm(arr)
    if arr.ndim != 3 or PACKED_CHANNELS not in (arr.shape[0], arr.shape[-1]):
        raise ValueError(f"a depth frame must be packed (3, H, W) / (H, W, 3), or (H, W) / (1, H, W) mm; "
                         f"got shape {arr.shape}")
    channel_first = arr.shape[0] == PACKED_CHANNELS and (arr.shape[-1] != PACKED_CHANNELS
                                                         or arr.dtype != np.uint8)  # LeRobot: float (3, H, W)
    if channel_first:
        arr = np.moveaxis(arr, 0, -1)
    if arr.dtype == np.uint8:
        hi, lo = arr[..., HI].astype(np.uint16), arr[..., LO].astype(np.uint16)
    else:
        scaled = np.rint(np.asarray(arr[..., :LO + 1], dtype=np.float64) * BYTE_MAX).clip(0, BYTE_MAX)
        hi, lo = scaled[..., HI].astype(np.uint16), scaled[..., LO].astype(np.uint16)
    return np.ascontiguousarray((hi << BYTE_BITS) | lo)


def _single_channel_mm(arr: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(arr)
    if arr.dtype == np.uint16:
        return arr
    if arr.dtype == np.int16:  # LeRobot read the legacy 16-bit PNG as signed: > 32767 mm would look negative
        return arr.view(np.uint16)
    return np.clip(np.rint(arr), 0, UINT16_VALUES - 1).astype(np.uint16)


# ------------------------------------------------------------------------------------------------ statistics
class DepthHistogram:
    """Per-millimetre histogram of a depth stream, over every STATS_STRIDE-th pixel of each row and column (as
    LeRobot subsamples images for its own statistics); min and max come from every pixel."""

    def __init__(self) -> None:
        self.counts = np.zeros(UINT16_VALUES, dtype=np.int64)
        self.frames = 0
        self.lo = UINT16_VALUES - 1
        self.hi = 0

    def add(self, depth_mm: np.ndarray) -> None:
        sample = depth_mm[::STATS_STRIDE, ::STATS_STRIDE]
        self.counts += np.bincount(sample.ravel(), minlength=UINT16_VALUES)
        self.lo = min(self.lo, int(depth_mm.min()))
        self.hi = max(self.hi, int(depth_mm.max()))
        self.frames += 1

    def merge(self, other: DepthHistogram) -> None:
        self.counts += other.counts
        self.frames += other.frames
        self.lo, self.hi = min(self.lo, other.lo), max(self.hi, other.hi)

    def stats(self) -> dict[str, float | int]:
        """Exact statistics in mm over the sampled pixels (invalid zeros included: they are data too), min and max
        over every pixel, `count` in frames; {} if empty. Plain numbers: they go into the feature's `info`."""
        total = self.counts.sum()
        if total == 0:
            return {}
        values = np.arange(UINT16_VALUES, dtype=np.float64)
        mean = float((values * self.counts).sum() / total)
        var = float(((values - mean) ** 2 * self.counts).sum() / total)
        cdf = np.cumsum(self.counts) / total
        out: dict[str, float | int] = {"min": float(self.lo), "max": float(self.hi), "mean": mean, "std": var ** 0.5}
        out.update({name: float(np.searchsorted(cdf, q)) for name, q in QUANTILES.items()})
        out["count"] = int(self.frames)
        return out

    def packed_stats(self) -> dict[str, list]:
        """LeRobot's image statistics of the packed frames (per channel, in [0, 1], shaped (3, 1, 1)), exact: each
        channel's byte histogram follows from the mm histogram. {} if empty."""
        from ..dataset_io.writing import ImageStats

        mm = np.arange(UINT16_VALUES, dtype=np.uint16)
        channels = ImageStats(PACKED_CHANNELS)
        for c, byte in enumerate(pack_depth(mm).T):  # channel c of every mm value
            channels.counts[c] = np.bincount(byte, weights=self.counts, minlength=BYTE_LEVELS).astype(np.int64)
        channels.frames = self.frames
        return channels.stats()


def write_depth_stats(root: Path, histograms: dict[str, DepthHistogram]) -> None:
    """After `finalize()`: each depth feature's exact packed-image statistics into meta/stats.json (LeRobot's own
    are subsampled, and averaged when datasets merge) and its exact mm statistics into its `info["stats_mm"]` in
    meta/info.json. Features whose histogram is empty are left alone."""
    from ..dataset_io.writing import replace_feature_stats, update_feature_info

    filled = {key: hist for key, hist in histograms.items() if hist.frames}
    if not filled:
        return
    replace_feature_stats(root, {key: hist.packed_stats() for key, hist in filled.items()})
    update_feature_info(root, {key: {STATS_MM_KEY: hist.stats()} for key, hist in filled.items()})
