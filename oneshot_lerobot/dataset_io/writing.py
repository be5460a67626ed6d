"""Writing LeRobot v3.0 datasets: what the project adds to LeRobot's `LeRobotDataset.create` / `add_frame` /
`save_episode` / `finalize`, in one place for the converter and the rollout writer.

- `wait_for_encoder`: back-pressure, so LeRobot's streaming video encoder never drops a frame.
- `stop_dataset_writers`: stop LeRobot's encoder and image-writer threads before a failed output is removed.
- `ImageStats` + `write_image_stats`: true RGB statistics in `meta/stats.json` (see the LeRobot 0.4.4 note below).
- `update_feature_info`: entries of a feature's `info` in `meta/info.json` (the exact depth statistics in mm).
- `write_dataset_card`: the `README.md` LeRobot's `push_to_hub` would write, plus the dataset's provenance.
- `merge_datasets`: LeRobot's `aggregate_datasets`, with its progress bars off when the caller is quiet.

Heavy modules (lerobot, huggingface_hub) are imported inside the functions that need them.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from ..constants import DATASET_CARD_FILE

__all__ = [
    "ImageStats",
    "merge_datasets",
    "stop_dataset_writers",
    "update_feature_info",
    "wait_for_encoder",
    "write_dataset_card",
    "write_image_stats",
]

STATS_FILE: Final = "meta/stats.json"  # LeRobot's STATS_PATH
INFO_FILE: Final = "meta/info.json"  # LeRobot's INFO_PATH
META_JSON_INDENT: Final = 4  # as LeRobot's write_info / write_stats indent
ENCODER_POLL_S: Final = 0.002  # s between checks of a full video encoder queue
CARD_LICENSE: Final = "apache-2.0"  # what `LeRobotDataset.push_to_hub` writes by default
CARD_TAGS: Final = ("oneshot-lerobot",)


# ------------------------------------------------------------------------------------------------ LeRobot's threads
def quiet_libraries() -> None:
    """LeRobot's writers (and `datasets` under them) print per-episode progress bars and notices that would bury the evaluation's own bar."""
    import logging
    import warnings

    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message="Converting input from bool", category=RuntimeWarning)
    warnings.filterwarnings("ignore", message="The video decoding and encoding capabilities of torchvision")
    logging.getLogger().setLevel(logging.WARNING)
    try:
        import lerobot.utils.utils as lerobot_utils

        import datasets

        datasets.disable_progress_bars()
        # LeRobot's SuppressProgressBars turns datasets' bars back on when it exits: keep them off
        lerobot_utils.enable_progress_bar = _no_op
    except ImportError:
        pass
    try:
        import av.logging

        av.logging.set_level(av.logging.ERROR)
    except (ImportError, AttributeError):
        pass


def _no_op() -> None:
    pass


def wait_for_encoder(ds: Any) -> None:
    """Back-pressure on LeRobot's streaming video encoder; call before every `add_frame`.

    LeRobot 0.4.4's `StreamingVideoEncoder.feed_frame` drops a frame (with a warning) when its queue is full, which
    suits a live camera but would silently lose data here: a converter reading from disk (or a simulator) is
    faster than the encoder, so it waits until every queue has room instead."""
    encoder = getattr(ds, "_streaming_encoder", None)
    queues = getattr(encoder, "_frame_queues", None) or {}
    for q in queues.values():
        while q.full():
            time.sleep(ENCODER_POLL_S)


def stop_dataset_writers(ds: Any) -> None:
    """Stop a LeRobotDataset's streaming-encoder and image-writer threads (best effort, while already failing), so
    nothing keeps writing into a folder the caller is about to remove."""
    encoder = getattr(ds, "_streaming_encoder", None)
    for call in (getattr(encoder, "cancel_episode", None), getattr(encoder, "close", None)):
        if call is not None:
            with contextlib.suppress(Exception):  # best effort while already failing
                call()
    if getattr(ds, "image_writer", None) is not None:
        with contextlib.suppress(Exception):
            ds.stop_image_writer()


# ------------------------------------------------------------------------------------------------ RGB statistics
# WHY (LeRobot 0.4.4, `lerobot/datasets/video_utils.py`, `_StreamingEncoderThread.run`): the streaming encoder feeds
# the uint8 frames it encodes to `RunningQuantileStats.update`, whose `np.mean(batch**2)` squares in uint8 and wraps
# around, so `meta/stats.json` gets an RGB std of ~0 (exactly 0.0 on the twin's images) and mean/std normalisation
# in LeRobot's trainers divides by ~0. `ImageStats` accumulates exact per-channel histograms of the frames as they
# are written and `write_image_stats` replaces those entries after `finalize()`. Drop both once LeRobot computes
# them in float (check: a converted dataset's `observation.images.*` std in meta/stats.json is not ~0).
PIXEL_LEVELS: Final = 256  # uint8
PIXEL_SCALE: Final = 255.0  # LeRobot stores image statistics for pixels in [0, 1]
IMAGE_STATS_STRIDE: Final = 2  # every 2nd pixel of every 2nd row: 1/4 of the pixels (LeRobot subsamples too)
QUANTILES: Final = {
    "q01": 0.01,
    "q10": 0.10,
    "q50": 0.50,
    "q90": 0.90,
    "q99": 0.99,
}  # LeRobot's DEFAULT_QUANTILES


class ImageStats:
    """Exact per-channel histograms of uint8 RGB frames (every IMAGE_STATS_STRIDE-th pixel of each row and
    column), mergeable across episodes and datasets; `stats()` gives LeRobot's layout."""

    def __init__(self, channels: int = 3) -> None:
        self.counts = np.zeros((channels, PIXEL_LEVELS), dtype=np.int64)
        self.frames = 0

    def add(self, rgb: np.ndarray) -> None:
        """One (H, W, C) uint8 frame, as given to `add_frame`."""
        image = np.asarray(rgb)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != self.counts.shape[0]:
            raise ValueError(
                f"ImageStats takes (H, W, {self.counts.shape[0]}) uint8 frames, got {image.dtype} "
                f"{image.shape}"
            )
        sample = image[::IMAGE_STATS_STRIDE, ::IMAGE_STATS_STRIDE]
        for c in range(self.counts.shape[0]):
            self.counts[c] += np.bincount(sample[..., c].ravel(), minlength=PIXEL_LEVELS)
        self.frames += 1

    def merge(self, other: ImageStats) -> None:
        self.counts += other.counts
        self.frames += other.frames

    def stats(self) -> dict[str, list]:
        """min/max/mean/std/q01..q99 per channel for pixels in [0, 1], each shaped (C, 1, 1) as LeRobot stores
        image statistics, and `count` (frames, as LeRobot's `compute_episode_stats` counts images); {} if empty."""
        total = self.counts.sum(axis=1)
        if self.frames == 0 or not total.all():
            return {}
        levels = np.arange(PIXEL_LEVELS, dtype=np.float64)
        mean = (self.counts * levels).sum(axis=1) / total
        var = (self.counts * (levels[None, :] - mean[:, None]) ** 2).sum(axis=1) / total
        cdf = np.cumsum(self.counts, axis=1) / total[:, None]
        seen = self.counts > 0
        out = {
            "min": np.argmax(seen, axis=1).astype(np.float64),
            "max": (PIXEL_LEVELS - 1 - np.argmax(seen[:, ::-1], axis=1)).astype(np.float64),
            "mean": mean,
            "std": np.sqrt(var),
        }
        for name, q in QUANTILES.items():
            out[name] = np.array([float(np.searchsorted(cdf[c], q)) for c in range(cdf.shape[0])])
        shaped: dict[str, list] = {k: (v / PIXEL_SCALE).reshape(-1, 1, 1).tolist() for k, v in out.items()}
        shaped["count"] = [int(self.frames)]
        return shaped


BASIC_STATS: Final = ("min", "max", "mean", "std", "count")


def replace_feature_stats(root: str | Path, stats: Mapping[str, dict[str, Any]]) -> None:
    """Replace the entries of `stats`' features in `meta/stats.json` of the finalized dataset at `root` (keeping
    only the statistic names LeRobot wrote there, plus the basic ones), where LeRobot's own are wrong: the RGB std
    below, and the 8-bit statistics of the lossless depth (`bags/depth.py`)."""
    path = Path(root) / STATS_FILE
    current = json.loads(path.read_text()) if path.exists() else {}
    for key, new in stats.items():
        old = current.get(key, {})
        current[key] = {k: v for k, v in new.items() if not old or k in old or k in BASIC_STATS}
    path.write_text(json.dumps(current, indent=META_JSON_INDENT))


def update_feature_info(root: str | Path, entries: Mapping[str, Mapping[str, Any]]) -> None:
    """Set entries of each named feature's `info` in `meta/info.json` of the finalized dataset at `root` (statistics
    derived from the data, such as the depth's in mm: `merge_datasets` leaves them out of the merged dataset)."""
    path = Path(root) / INFO_FILE
    info = json.loads(path.read_text())
    for key, new in entries.items():
        feature = info["features"][key]
        feature["info"] = {**(feature.get("info") or {}), **new}
    path.write_text(json.dumps(info, indent=META_JSON_INDENT))


STATS_MM_KEY: Final = "stats_mm"  # a depth feature's exact statistics in mm, in its `info` (`bags/depth.py`)
#: keys of a feature's `info` that describe its data rather than its format (`update_feature_info` writes them):
#: they differ between the datasets a merge joins, and the merged dataset's are written after the merge
DATA_INFO_KEYS: Final = (STATS_MM_KEY,)


def write_image_stats(root: str | Path, stats: Mapping[str, ImageStats]) -> None:
    """`ImageStats.stats()` of each RGB feature into `meta/stats.json` (features with no frame are left alone)."""
    replace_feature_stats(root, {key: s for key, s in ((k, v.stats()) for k, v in stats.items()) if s})


# ------------------------------------------------------------------------------------------------ the dataset card
def write_dataset_card(
    root: str | Path,
    *,
    repo_id: str,
    provenance: Sequence[str] = (),
    description: str | None = None,
    tags: Sequence[str] = (),
    license: str | None = CARD_LICENSE,
) -> Path:
    """Write `README.md` into the dataset root: the card LeRobot's `push_to_hub` writes (LeRobot's
    `create_lerobot_dataset_card`, with `meta/info.json` as the dataset structure), its description followed by a
    "Provenance" list of `provenance` markdown lines (what the dataset was made from; a line indented by two spaces
    nests under the one before). Returns the card's path."""
    from lerobot.datasets.utils import create_lerobot_dataset_card

    root = Path(root)
    info = json.loads((root / INFO_FILE).read_text())
    parts = [description.strip()] if description else []
    if provenance:
        items = [
            f"{line[: len(line) - len(line.lstrip())]}- {line.lstrip()}" for line in provenance
        ]  # indent: nest
        parts.append("### Provenance\n\n" + "\n".join(items))
    card = create_lerobot_dataset_card(
        tags=[*CARD_TAGS, *tags],
        dataset_info=info,
        license=license,
        repo_id=repo_id,
        dataset_description="\n\n".join(parts),
    )
    out = root / DATASET_CARD_FILE
    card.save(str(out))
    return out


# ------------------------------------------------------------------------------------------------ merging
@contextlib.contextmanager
def _aggregate_bars(show: bool) -> Iterator[None]:
    """LeRobot 0.4.4's `aggregate_datasets` draws two tqdm bars per merge and has no switch for them; this is the
    project's one place that turns them off (only for the duration of one merge; no global TQDM_DISABLE)."""
    if show:
        yield
        return
    import functools
    import types

    import tqdm as tqdm_module
    from lerobot.datasets import aggregate

    saved = aggregate.tqdm
    aggregate.tqdm = types.SimpleNamespace(tqdm=functools.partial(tqdm_module.tqdm, disable=True))
    try:
        yield
    finally:
        aggregate.tqdm = saved


def _format_features(features: Mapping[str, dict]) -> dict[str, dict]:
    """Features without their DATA_INFO_KEYS: what must agree between datasets that merge."""
    out = {}
    for key, feature in features.items():
        info = feature.get("info")
        if isinstance(info, dict) and any(k in info for k in DATA_INFO_KEYS):
            feature = {**feature, "info": {k: v for k, v in info.items() if k not in DATA_INFO_KEYS}}
        out[key] = feature
    return out


@contextlib.contextmanager
def _merge_by_format() -> Iterator[None]:
    """LeRobot 0.4.4's `aggregate_datasets` refuses datasets whose features differ in any way (its
    `validate_all_metadata`), statistics we keep in a feature's `info` included, and gives the merged dataset the
    first part's features. For the duration of one merge, parts are compared without DATA_INFO_KEYS and the merged
    dataset gets none (the caller writes the merged ones)."""
    from lerobot.datasets import aggregate

    saved = aggregate.validate_all_metadata

    def validate(all_metadata):
        for meta in all_metadata:
            meta.info["features"] = _format_features(meta.info["features"])
        return saved(all_metadata)

    aggregate.validate_all_metadata = validate
    try:
        yield
    finally:
        aggregate.validate_all_metadata = saved


def merge_datasets(
    parts: Sequence[str | Path], out: str | Path, repo_id: str, *, progress: bool = False
) -> Path:
    """Join the datasets `parts` (in that order) into a new dataset at `out` with LeRobot's `aggregate_datasets`
    (episodes renumbered, statistics merged by count; a feature's DATA_INFO_KEYS are left out). The parts are left
    in place, unchanged."""
    from lerobot.datasets.aggregate import aggregate_datasets

    with _aggregate_bars(progress), _merge_by_format():
        aggregate_datasets(
            [repo_id] * len(parts), repo_id, roots=[Path(p) for p in parts], aggr_root=Path(out)
        )
    return Path(out)
