"""Fixtures of the perception tests: one short full-resolution twin demonstration (seed 0, 20 balls), recorded and
converted once per session, and a twin with the full 640x480 camera for single rendered frames."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT

TWIN_RECIPE = REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"
TWIN_OBJECTS = REPO_ROOT / "datasets" / "objects" / "twin_cell.yaml"
DEMO_BALLS = 20  # markers need the full camera; few balls keep the physics cheap


def full_camera_config(**changes):
    """The real cell's 640x480 camera (markers are too small at 160x120) with a 20-ball bed."""
    from oneshot_lerobot.twin.config import TwinConfig

    return TwinConfig(n_balls=DEMO_BALLS).replace(**changes)


@pytest.fixture(scope="session")
def demo_dataset(tmp_path_factory) -> Path:
    """A converted human demonstration (seed 0): the dataset root."""
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.recorder import record_demonstration

    root = tmp_path_factory.mktemp("perception_demo")
    bag = root / "demo_mcap"
    record_demonstration(bag, "mcap", seed=0, n_balls=DEMO_BALLS, base=full_camera_config(), progress=False)
    out = root / "dataset"
    convert_bags([bag], load_recipe(TWIN_RECIPE), out, quiet=True)
    return out


@pytest.fixture(scope="session")
def demo_tracks(demo_dataset):
    from oneshot_lerobot.perception import load_objects, track_episode

    return track_episode(demo_dataset, load_objects(TWIN_OBJECTS))


def shallow_copy(dataset: Path, dest: Path) -> Path:
    """A copy of a dataset root whose meta/ can be edited: data/ and videos/ are symlinks."""
    dest.mkdir(parents=True)
    shutil.copytree(dataset / "meta", dest / "meta")
    for sub in ("data", "videos"):
        os.symlink(dataset / sub, dest / sub)
    return dest
