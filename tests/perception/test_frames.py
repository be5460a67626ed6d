"""The fast RGB-D reader on a two-episode dataset: episode k's frame i is LeRobotDataset's item
dataset_from_index + i, and only observation.* is read."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import small_config
from tests.perception.conftest import TWIN_RECIPE


@pytest.fixture(scope="module")
def two_episodes(tmp_path_factory):
    """Two small (160x120) demonstrations converted into one dataset."""
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.recorder import record_demonstration

    root = tmp_path_factory.mktemp("two_episodes")
    bags = []
    for seed in (3, 4):
        bag = root / f"demo_{seed}"
        record_demonstration(bag, "mcap", seed=seed, n_balls=10, base=small_config(), progress=False)
        bags.append(bag)
    out = root / "dataset"
    convert_bags(bags, load_recipe(TWIN_RECIPE), out, quiet=True)
    return out


def test_second_episode_frames_match_lerobot(two_episodes):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.bags.depth import depth_to_mm
    from oneshot_lerobot.perception.frames import episode_source, iter_rgbd

    ds = LeRobotDataset("local/x", root=two_episodes, video_backend="pyav")
    first, second = episode_source(two_episodes, 0), episode_source(two_episodes, 1)
    assert first.length + second.length == len(ds)
    assert second.dataset_from_index == first.length
    check = {0, 1, second.length // 2, second.length - 1}
    count = 0
    for i, rgb, depth in iter_rgbd(second):
        assert i == count
        count += 1
        if i in check:
            item = ds[second.dataset_from_index + i]
            assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == i
            theirs = np.rint(item["observation.images.kinect"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            np.testing.assert_array_equal(rgb, theirs)
            np.testing.assert_array_equal(depth, depth_to_mm(item["observation.depth.kinect"]))
    assert count == second.length


def test_small_images_show_no_markers(two_episodes):
    """At 160x120 the markers are a few pixels wide: the tracker says so instead of returning empty tracks."""
    from oneshot_lerobot.perception import PerceptionError, track_episode
    from oneshot_lerobot.twin.object_database import twin_objects

    with pytest.raises(PerceptionError, match=r"no object of the database .*was seen: scoop \(markers 0, 3\), source "
                                              r"\(marker 1\), target \(marker 2\); marker ids seen in the episode "
                                              r"\(DICT_4X4_50\): none"):
        track_episode(two_episodes, twin_objects(), episode=1)
