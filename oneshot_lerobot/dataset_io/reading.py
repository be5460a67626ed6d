"""The project's one reader of LeRobot v3.0 datasets: metadata, an episode's files and columns, the project's own
meta files (`meta/conversion.json`, `meta/eval.json`, ...).

Built on LeRobot 0.4.4's public `LeRobotDatasetMetadata` (paths, features, fps, the episodes table) so that a layout
change in LeRobot reaches one module. Two things it adds:

- a root that is not a complete local dataset is refused with one line *before* LeRobot sees it: given a root that
  lacks its meta files, `LeRobotDatasetMetadata` falls back to downloading from the hub (and leaves an empty
  `meta/` folder behind); nothing here reaches the network or sets an environment variable;
- an episode's non-video columns come straight from its data parquet (no video decoding, no torch tensors).

LeRobot (and torch through it, ~7 s) is imported inside the functions that need it; importing this module is cheap.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import OneShotError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

INFO_FILE = "meta/info.json"
TASKS_FILE = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
SUPPORTED_MAJOR = "v3"  # LeRobot's codebase_version this reader (and LeRobot 0.4.4) reads
LOCAL_REPO_ID = "local/dataset"  # LeRobot wants a repo id; for a local root it only appears in messages
VIDEO_DTYPE = "video"
IMAGE_DTYPE = "image"
EPISODE_INDEX = "episode_index"
FRAME_INDEX = "frame_index"


class DatasetError(OneShotError, ValueError):
    """A folder that is not a (complete) LeRobot v3.0 dataset, or an episode / column / meta file it lacks."""


@dataclass(frozen=True)
class EpisodeFiles:
    """Where one episode lives inside a dataset root (absolute paths), and its span in the dataset."""

    root: Path
    episode: int
    length: int  # frames
    dataset_from_index: int  # the episode's first frame as a dataset-wide index (`LeRobotDataset[i]`)
    data_path: Path  # the parquet holding the episode's rows (with other episodes')
    video_key: str | None = None
    video_path: Path | None = None  # the video file holding the episode's frames of `video_key`
    video_from_timestamp: float = 0.0  # s: the episode's first frame inside that video file


def open_metadata(root: str | Path, repo_id: str = LOCAL_REPO_ID) -> LeRobotDatasetMetadata:
    """LeRobot's metadata of the local dataset at `root`; `DatasetError` (one line) when `root` is not one.

    The meta files are checked first, so LeRobot never falls back to the hub for a wrong or incomplete folder."""
    root = Path(root)
    _check_layout(root)
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    try:
        return LeRobotDatasetMetadata(repo_id, root=root)
    except (OSError, ValueError, KeyError, NotImplementedError) as exc:  # a corrupt parquet, an unknown version
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetError(f"{root}: LeRobot cannot read the dataset's metadata ({first})") from None


def _check_layout(root: Path) -> None:
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    info_path = root / INFO_FILE
    if not info_path.is_file():
        raise DatasetError(f"{root} is not a LeRobot dataset (no {INFO_FILE}): pass a dataset folder (what `oneshot "
                           "convert` wrote, or the rollouts of an eval, a self-evaluation or a coaching)")
    info = _read_json(info_path, root)
    version = str(info.get("codebase_version", "")) if isinstance(info, dict) else ""
    if not version.startswith(SUPPORTED_MAJOR):
        raise DatasetError(f"{root}: dataset version {version or 'unknown'} is not LeRobot {SUPPORTED_MAJOR}.x: "
                           "convert it again (or with LeRobot's v2.1 -> v3.0 converter)")
    missing = [p for p in (TASKS_FILE,) if not (root / p).is_file()]
    if not any((root / EPISODES_DIR).glob("*/*.parquet")):
        missing.append(f"{EPISODES_DIR}/*/*.parquet")
    if missing:
        raise DatasetError(f"{root}: the dataset is incomplete (missing {', '.join(missing)}): was it finalized? "
                           "write it again")


def _episode_row(meta: LeRobotDatasetMetadata, episode: int) -> dict[str, Any]:
    total = int(meta.total_episodes)
    if not isinstance(episode, int) or isinstance(episode, bool) or not 0 <= episode < total:
        span = f"0..{total - 1}" if total else "none"
        raise DatasetError(f"{meta.root}: no episode {episode!r} (episodes: {span})")
    row = meta.episodes[episode]
    if int(row[EPISODE_INDEX]) != episode:
        raise DatasetError(f"{meta.root}: {EPISODES_DIR} is out of order (row {episode} holds episode "
                           f"{row[EPISODE_INDEX]})")
    return row


def episode_files(meta: LeRobotDatasetMetadata, episode: int, video_key: str | None = None) -> EpisodeFiles:
    """The files of `episode` (and of its `video_key` stream, when given); `DatasetError` when one is missing."""
    root = Path(meta.root)
    row = _episode_row(meta, episode)
    data_path = root / meta.get_data_file_path(episode)
    if not data_path.is_file():
        raise DatasetError(f"{root}: episode {episode}'s data file {data_path.relative_to(root)} is missing")
    video_path, from_ts = None, 0.0
    if video_key is not None:
        feature = meta.features.get(video_key)
        if feature is None or feature.get("dtype") != VIDEO_DTYPE:
            videos = ", ".join(meta.video_keys) or "none"
            raise DatasetError(f"{root}: {video_key} is not a video feature of the dataset (videos: {videos})")
        video_path = root / meta.get_video_file_path(episode, video_key)
        if not video_path.is_file():
            raise DatasetError(f"{root}: episode {episode}'s video file {video_path.relative_to(root)} is missing")
        from_ts = float(row[f"videos/{video_key}/from_timestamp"])
    return EpisodeFiles(root=root, episode=episode, length=int(row["length"]),
                        dataset_from_index=int(row["dataset_from_index"]), data_path=data_path, video_key=video_key,
                        video_path=video_path, video_from_timestamp=from_ts)


def table_columns(meta: LeRobotDatasetMetadata) -> list[str]:
    """The features stored in the data parquet's columns that are not images: vectors, scalars, indices."""
    return [k for k, v in meta.features.items() if v.get("dtype") not in (VIDEO_DTYPE, IMAGE_DTYPE)]


def load_episode_table(root: str | Path, episode: int, columns: list[str] | tuple[str, ...] | None = None, *,
                       meta: LeRobotDatasetMetadata | None = None) -> pd.DataFrame:
    """One episode's rows of the data parquet as a pandas DataFrame, sorted by frame_index (index 0..n-1).

    `columns=None` reads every non-image, non-video feature (`table_columns`); a list reads those columns (image
    features such as the lossless depth PNGs are parquet columns too; video features are not and are refused) plus
    `frame_index`. Pass `meta` (from `open_metadata`) to skip opening the metadata again."""
    import pyarrow.parquet as pq

    meta = open_metadata(root) if meta is None else meta
    files = episode_files(meta, episode)
    if columns is None:
        wanted = table_columns(meta)
    else:
        wanted = list(dict.fromkeys(columns))
        videos = [c for c in wanted if meta.features.get(c, {}).get("dtype") == VIDEO_DTYPE]
        if videos:
            raise DatasetError(f"{files.root}: {videos[0]} is a video feature, not a column of the data files: "
                               "decode it from the episode's video")
    if FRAME_INDEX not in wanted:
        wanted.append(FRAME_INDEX)
    schema = pq.read_schema(files.data_path).names
    absent = [c for c in wanted if c not in schema]
    if absent:
        have = ", ".join(c for c in schema if c not in (EPISODE_INDEX, FRAME_INDEX)) or "none"
        raise DatasetError(f"{files.root}: no column {absent[0]} in {files.data_path.relative_to(files.root)} "
                           f"(columns: {have})")
    table = pq.read_table(files.data_path, columns=wanted, filters=[(EPISODE_INDEX, "==", episode)])
    frame = table.to_pandas().sort_values(FRAME_INDEX, kind="stable").reset_index(drop=True)
    if len(frame) != files.length:
        raise DatasetError(f"{files.root}: episode {episode} has {len(frame)} rows in "
                           f"{files.data_path.relative_to(files.root)} but its metadata says {files.length} frames")
    return frame


def read_meta_json(root: str | Path, relpath: str, *, required: bool = True) -> dict[str, Any] | None:
    """The JSON object in `root/relpath` (e.g. constants.CONVERSION_FILE); None for a missing file when not
    `required`, else a `DatasetError`, as for a file that is not a JSON object."""
    root = Path(root)
    path = root / relpath
    if not path.is_file():
        if not required:
            return None
        raise DatasetError(f"{root}: no {relpath} (the dataset was not written by oneshot, or was written without it)")
    data = _read_json(path, root)
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _read_json(path: Path, root: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg}): write the dataset again") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text file (in dataset {root})") from None
