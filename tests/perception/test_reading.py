"""The project's dataset reader (`dataset_io.reading`) on a converted demonstration: LeRobot's metadata opened
without any hub fallback, an episode's files and columns, the project's own meta files, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oneshot_lerobot.constants import CONVERSION_FILE, DEPTH_KEY, RGB_KEY
from oneshot_lerobot.dataset_io.reading import (
    DatasetError,
    episode_files,
    load_episode_table,
    open_metadata,
    read_meta_json,
)
from oneshot_lerobot.errors import OneShotError
from tests.perception.conftest import shallow_copy


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text and isinstance(exc_info.value, OneShotError) and isinstance(exc_info.value, ValueError)
    return text


def test_metadata_and_episode_files(demo_dataset):
    meta = open_metadata(demo_dataset)
    assert meta.total_episodes == 1 and meta.fps == 30 and RGB_KEY in meta.video_keys
    files = episode_files(meta, 0, RGB_KEY)
    assert files.data_path.is_file() and files.video_path.is_file()
    assert files.data_path.is_relative_to(demo_dataset) and files.video_path.is_relative_to(demo_dataset)
    assert files.length == meta.total_frames and files.dataset_from_index == 0 and files.video_from_timestamp == 0.0
    assert episode_files(meta, 0).video_path is None
    with pytest.raises(DatasetError) as info:
        episode_files(meta, 0, DEPTH_KEY)  # a parquet image feature, not a video
    assert f"{DEPTH_KEY} is not a video feature" in _one_line(info)
    with pytest.raises(DatasetError, match=r"no episode 1 \(episodes: 0\.\.0\)"):
        episode_files(meta, 1)


def test_episode_table_is_the_parquet_sorted_by_frame(demo_dataset):
    import pandas as pd

    meta = open_metadata(demo_dataset)
    table = load_episode_table(demo_dataset, 0)
    files = episode_files(meta, 0)
    raw = pd.read_parquet(files.data_path)
    assert len(table) == files.length == len(raw)
    assert table["frame_index"].tolist() == list(range(files.length))
    assert RGB_KEY not in table.columns and DEPTH_KEY not in table.columns  # no images by default
    vector = "ground_truth.scoop_pose"  # the twin recipe's demo has no observation.state: a pose vector instead
    assert set(table.columns) == set(raw.columns) - {RGB_KEY, DEPTH_KEY} and vector in table.columns
    expected = raw.sort_values("frame_index")[vector].to_numpy()
    np.testing.assert_array_equal(np.stack(table[vector].to_numpy()), np.stack(expected))
    depth = load_episode_table(demo_dataset, 0, [DEPTH_KEY], meta=meta)
    assert list(depth.columns) == [DEPTH_KEY, "frame_index"]
    with pytest.raises(DatasetError) as info:
        load_episode_table(demo_dataset, 0, [RGB_KEY])
    assert "is a video feature" in _one_line(info)
    with pytest.raises(DatasetError) as info:
        load_episode_table(demo_dataset, 0, ["observation.wrench"])
    assert "no column observation.wrench" in _one_line(info)


def test_not_a_dataset_is_refused_before_lerobot_looks_at_the_hub(tmp_path, demo_dataset):
    with pytest.raises(DatasetError) as info:
        open_metadata(tmp_path)
    assert "not a LeRobot dataset (no meta/info.json)" in _one_line(info)
    assert list(tmp_path.iterdir()) == []  # LeRobot's hub fallback would have left an empty meta/ folder
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_metadata(tmp_path / "missing")
    assert not (tmp_path / "missing").exists()
    half = tmp_path / "half"
    (half / "meta").mkdir(parents=True)
    (half / "meta" / "info.json").write_text((demo_dataset / "meta" / "info.json").read_text())
    with pytest.raises(DatasetError) as info:
        open_metadata(half)
    assert "incomplete (missing meta/tasks.parquet, meta/episodes/*/*.parquet)" in _one_line(info)
    old = shallow_copy(demo_dataset, tmp_path / "old")
    info_json = json.loads((old / "meta" / "info.json").read_text())
    info_json["codebase_version"] = "v2.1"
    (old / "meta" / "info.json").write_text(json.dumps(info_json))
    with pytest.raises(DatasetError, match="dataset version v2.1 is not LeRobot v3.x"):
        open_metadata(old)


def test_missing_data_file_is_named(tmp_path, demo_dataset):
    copy = tmp_path / "copy"
    copy.mkdir()
    import shutil

    shutil.copytree(demo_dataset / "meta", copy / "meta")
    with pytest.raises(DatasetError) as info:
        load_episode_table(copy, 0)
    assert "episode 0's data file data/" in _one_line(info) and "is missing" in str(info.value)


def test_project_meta_files(tmp_path, demo_dataset):
    conversion = read_meta_json(demo_dataset, CONVERSION_FILE)
    assert "cameras" in conversion
    assert read_meta_json(demo_dataset, "meta/eval.json", required=False) is None
    with pytest.raises(DatasetError, match=r"no meta/eval.json"):
        read_meta_json(demo_dataset, "meta/eval.json")
    bad = shallow_copy(demo_dataset, tmp_path / "bad")
    (bad / CONVERSION_FILE).write_text('{"cameras": [1,\n')
    with pytest.raises(DatasetError) as info:
        read_meta_json(bad, CONVERSION_FILE)
    assert "conversion.json: not valid JSON (line 2" in _one_line(info)
    (bad / CONVERSION_FILE).write_text("[1, 2]")
    with pytest.raises(DatasetError, match="expected a JSON object, got list"):
        read_meta_json(bad, CONVERSION_FILE)
