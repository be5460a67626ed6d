"""Tests of the LeRobot policy; `learned_policy_folder` builds the one policy folder they (and tests/envs) share."""

from __future__ import annotations

import os
from pathlib import Path

from tests.conftest import REPO_ROOT

DEMO_SEED = 0
DEMO_BALLS = 40  # few balls: recording and conversion stay cheap; markers need the full 640x480 image


def learned_policy_folder(tmp_path_factory) -> Path:
    """The real path, once per test session: record a demonstration on the twin, convert it, `learn` from pixels.

    The folder lives under the session's base temp dir, so test modules that each ask for it share one build."""
    root = tmp_path_factory.getbasetemp() / "oneshot_policy_fixture"
    policy = root / "policy"
    if (policy / "config.json").is_file():
        return policy
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.learn import learn
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.recorder import record_demonstration

    os.environ["HF_HUB_OFFLINE"] = "1"
    root.mkdir(parents=True, exist_ok=True)
    bag = root / "demo.bag"
    record_demonstration(bag, "ros1", seed=DEMO_SEED, n_balls=DEMO_BALLS, base=TwinConfig(), overwrite=True,
                         progress=False)
    dataset = root / "dataset"
    convert_bags([bag], load_recipe(REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"), dataset,
                 overwrite=True, quiet=True)
    learn(dataset, policy, overwrite=True, progress=False)
    return policy
