"""`oneshot learn` end to end on a small recorded demo, and its bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import REPO_ROOT

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
SKILLS = ["approach", "scoop", "retract", "transport", "unscoop"]
GRAIN_G = 4.11  # one 5 mm steel ball


@pytest.fixture(scope="module")
def demo_dataset(tmp_path_factory):
    """One twin demonstration at the Kinect's full resolution (markers need the pixels), few balls."""
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.recorder import record_demonstration

    os.environ["HF_HUB_OFFLINE"] = "1"
    root = tmp_path_factory.mktemp("learn")
    bag = root / "demo"
    record_demonstration(bag, "mcap", seed=3, n_balls=150, base=TwinConfig(), progress=False)
    out = root / "ds"
    convert_bags([bag], load_recipe(REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"), out, quiet=True)
    return out


def _run(*args):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=600)


@pytest.mark.parametrize("poses", ["ground_truth", "perception"])
def test_learn_writes_the_skill_sequence(tmp_path, demo_dataset, poses):
    from oneshot_lerobot.learn import learn

    out = tmp_path / "policy"
    result = learn(demo_dataset, out, poses=poses)
    assert result.skills == SKILLS
    assert result.truth == SKILLS
    seq = json.loads((out / "skill_sequence.json").read_text())
    assert [s["skill"] for s in seq["skills"]] == SKILLS
    first = seq["skills"][1]  # the scoop
    assert first["reference_object"] == "source"
    assert first["goal_state"]["tool_state"] == "filled"
    seg = first["segment"]
    assert seg["frame_end"] > seg["frame_start"] and len(first["relative_trajectory"]["values"]) == seg["frame_end"] - seg["frame_start"]
    report = json.loads((out / "learn_report.json").read_text())
    assert report["boundary_error_frames"]["median"] <= 3
    assert report["frame_f1"] >= 0.9
    # the dataset carries the twin's ground-truth masses: learn prints them beside its own estimate of s*
    truth_g = 1000 * report["carried_truth_kg"]
    perceived_g = 1000 * report["demo_goal"]["carried"]["mass_kg"]
    assert report["carried_truth_kg"] >= 0 and abs(perceived_g - truth_g) <= max(0.5 * truth_g, 2 * GRAIN_G)
    assert any("ground truth: " + format(truth_g, ".1f") + " g" in line for line in result.lines())
    for name in ("timeline.png", "skill_classifier.joblib", "tracked_poses.npz", "objects.yaml"):
        assert (out / name).is_file(), name
    assert (out / "timeline.png").stat().st_size > 20_000


def test_learn_cli_bad_input(tmp_path, demo_dataset):
    not_ds = tmp_path / "not_a_dataset"
    not_ds.mkdir()
    proc = _run("learn", "--dataset", str(not_ds), "--out", str(tmp_path / "p"))
    assert proc.returncode == 2 and "is not a LeRobot dataset" in proc.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "p").exists()
    proc = _run("learn", "--dataset", str(demo_dataset), "--out", str(tmp_path / "p"), "--episode", "7")
    assert proc.returncode == 2 and "episode 7 does not exist" in proc.stderr
    bad_db = tmp_path / "objects.yaml"
    bad_db.write_text("version: 1\nobjects: []\n")
    proc = _run("learn", "--dataset", str(demo_dataset), "--out", str(tmp_path / "p"), "--objects", str(bad_db),
                "--poses", "ground_truth")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert not (tmp_path / "p").exists()
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_learn_refuses_an_existing_folder_without_overwrite(tmp_path, demo_dataset):
    from oneshot_lerobot.errors import OutputExistsError
    from oneshot_lerobot.learn import learn

    out = tmp_path / "policy"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    with pytest.raises(OutputExistsError, match="policy folder exists.*--overwrite"):
        learn(demo_dataset, out, poses="ground_truth")
    assert [p.name for p in out.iterdir()] == ["mine.txt"] and (out / "mine.txt").read_text() == "keep"


def test_the_default_object_database_is_package_data():
    from oneshot_lerobot import learn, resources

    assert learn.DEFAULT_OBJECTS == resources.TWIN_OBJECTS and learn.DEFAULT_OBJECTS.is_file()
    assert not hasattr(learn, "REPO_ROOT")
