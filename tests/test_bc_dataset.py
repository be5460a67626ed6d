"""`oneshot learn --bc-dataset`: the demonstration as a behaviour-cloning LeRobot dataset.

Built on the session's shared demonstration (`tests.policies.learned_policy_folder`: recorded, converted and learned
from pixels once): the perceived policy folder's BC dataset is written directly (seconds), and the CLI learns once
more from ground-truth poses (no perception) with `--bc-dataset`, so both paths are checked against the replay
baseline and the learned segments of their own policy folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.constants import (
    ACTION,
    ACTION_DIM,
    BC_META_FILE,
    OBS_STATE,
    PIK,
    RGB_KEY,
    SEGMENT_INDEX,
    SKILL_INDEX,
    STATE_NAMES,
    TOOL_POSE_NAMES,
)
from tests.conftest import REPO_ROOT

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
VIZ = Path(sys.executable).parent / "lerobot-dataset-viz"  # the venv running the tests
REENCODE_MAX_MEAN_ABS = 3.0  # grey levels: the video is decoded and re-encoded (lossy AV1), not shifted in time
POSE = len(TOOL_POSE_NAMES)  # the state, and the pose part of the action


def _run(*args, timeout=600):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


@pytest.fixture(scope="module")
def demo(learned):
    return learned.parent / "dataset"  # where learned_policy_folder converted the demonstration


@pytest.fixture(scope="module")
def perceived(learned, demo, tmp_path_factory):
    """(policy folder, its BC dataset) for the policy learned from pixels."""
    from oneshot_lerobot.bc_dataset import write_bc_dataset

    out = tmp_path_factory.mktemp("bc_perceived") / "bc"
    write_bc_dataset(learned, demo, out)
    return learned, out


@pytest.fixture(scope="module")
def from_cli(demo, tmp_path_factory):
    """(policy folder, its BC dataset, the CLI's stdout) of `oneshot learn --poses ground_truth --bc-dataset`."""
    root = tmp_path_factory.mktemp("bc_cli")
    policy, bc = root / "policy", root / "bc"
    proc = _run("learn", "--dataset", str(demo), "--out", str(policy), "--poses", "ground_truth",
                "--bc-dataset", str(bc))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return policy, bc, proc.stdout


@pytest.fixture(params=["perceived", "from_cli"])
def written(request):
    policy, bc, *_ = request.getfixturevalue(request.param)
    return policy, bc


def _table(root):
    from oneshot_lerobot.dataset_io.reading import load_episode_table

    return load_episode_table(root, 0)


def _column(table, key):
    return np.stack(table[key].to_numpy())


def test_the_cli_writes_the_policy_folder_and_the_bc_dataset(from_cli):
    policy, bc, stdout = from_cli
    assert f"behaviour-cloning dataset: {bc}" in stdout
    report = json.loads((policy / "learn_report.json").read_text())
    assert report["bc_dataset"]["root"] == str(bc.resolve()) and report["bc_dataset"]["frames"] == report["frames"]
    meta = json.loads((bc / BC_META_FILE).read_text())
    assert meta["policy"] == str(policy.resolve()) and meta["pose_source"] == "ground_truth"  # not the staging folder
    assert (bc / "README.md").is_file() and "Provenance" in (bc / "README.md").read_text()
    assert not [p for p in bc.parent.iterdir() if ".partial" in p.name]


def test_it_loads_with_lerobot_with_state_action_and_the_demos_frames(written, demo):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.dataset_io.reading import open_metadata
    from oneshot_lerobot.perception.frames import episode_source, iter_rgbd

    _, bc = written
    ds = LeRobotDataset("local/bc", root=bc)
    source = open_metadata(demo)
    assert ds.meta.info["codebase_version"] == "v3.0"
    assert ds.fps == source.fps and ds.num_episodes == 1 and ds.num_frames == source.episodes[0]["length"]
    features = ds.meta.features
    assert features[OBS_STATE]["shape"] == (POSE,) and features[OBS_STATE]["names"] == list(TOOL_POSE_NAMES)
    assert features[ACTION]["shape"] == (ACTION_DIM,) and features[RGB_KEY]["dtype"] == "video"
    assert features[SKILL_INDEX]["dtype"] == features[SEGMENT_INDEX]["dtype"] == "int64"
    assert features[PIK]["dtype"] == "bool"
    assert ds.meta.tasks.index.tolist() == list(source.episodes[0]["tasks"])
    last = ds.num_frames - 1
    frames = {i: rgb for i, rgb, _ in iter_rgbd(episode_source(demo, 0)) if i in (0, last)}
    for i, rgb in frames.items():
        item = ds[i]
        assert item[OBS_STATE].shape == (POSE,) and item[ACTION].shape == (ACTION_DIM,)
        assert item["frame_index"] == i and item["task"] == ds.meta.tasks.index[0]
        decoded = item[RGB_KEY].permute(1, 2, 0).numpy() * 255.0
        assert np.abs(decoded - rgb).mean() < REENCODE_MAX_MEAN_ABS


def test_actions_are_the_replay_baselines_one_step_ahead(written):
    """state[t] is the pose the replay baseline sends at step t, action[t] exactly what it sends at step t + 1."""
    from oneshot_lerobot.skills.runtime import SkillRuntime

    policy, bc = written
    table = _table(bc)
    state, action = _column(table, OBS_STATE), _column(table, ACTION)
    runtime = SkillRuntime.from_folder(policy, mode="replay")
    robot = np.zeros(len(STATE_NAMES))
    robot[STATE_NAMES.index("tcp.qw")] = 1.0  # a dummy robot state: the replay does not look at it
    replay = np.stack([runtime.act(robot) for _ in range(len(table))])
    assert runtime.done and np.isfinite(state).all() and np.isfinite(action).all()
    assert np.array_equal(action[:-1], replay[1:]) and np.array_equal(action[-1], replay[-1])
    assert np.array_equal(state, replay[:, :POSE])
    assert not action[:, POSE:].any()  # zero wrench


def test_skill_index_and_piks_are_the_policy_folders_segments(written):
    from oneshot_lerobot.evaluation.rollout_dataset import skill_vocabulary
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    policy, bc = written
    table = _table(bc)
    skill, segment, pik = (_column(table, k).reshape(-1) for k in (SKILL_INDEX, SEGMENT_INDEX, PIK))
    meta = json.loads((bc / BC_META_FILE).read_text())
    sequence = pf.read_skill_sequence(policy)
    vocab = skill_vocabulary(sequence.names)
    assert meta["skill_vocabulary"] == vocab
    expected = np.full(len(table), -1)
    for i, spec in enumerate(sequence.skills):
        if spec.segment is not None:
            span = slice(spec.segment.frame_start, spec.segment.frame_end)
            assert (skill[span] == vocab.index(spec.skill)).all() and (segment[span] == i).all()
            expected[span] = i
    assert np.array_equal(segment, expected) and np.array_equal(skill == -1, expected == -1)
    names = [vocab[k] for k in skill[np.r_[True, np.diff(skill) != 0]] if k >= 0]
    assert names == [s.skill for s in sequence.skills if s.segment is not None]
    keypoints = json.loads((policy / pf.LEARN_REPORT_FILE).read_text())["keypoints"]
    assert keypoints and sorted(np.flatnonzero(pik).tolist()) == sorted({k["frame"] for k in keypoints})


def test_lerobot_dataset_viz_writes_an_rrd(perceived, tmp_path):
    _, bc = perceived
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([str(VIZ), "--repo-id", "local/x", "--root", str(bc), "--episode-index", "0", "--save", "1",
                           "--output-dir", str(tmp_path), "--num-workers", "0"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rrd = list(tmp_path.glob("*.rrd"))
    assert len(rrd) == 1 and rrd[0].stat().st_size > 0


def test_lost_frames_are_bridged_like_the_replay():
    from oneshot_lerobot.bc_dataset import states_and_actions

    tool = np.tile([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0], (5, 1))
    tool[:, 0] += np.arange(5) * 0.01
    tool[[0, 2]] = np.nan
    state, action = states_and_actions(tool)
    assert np.isfinite(state).all() and state.dtype == action.dtype == np.float32
    assert state[0, 0] == state[1, 0] == np.float32(0.11) and state[2, 0] == np.float32(0.11)  # first seen, last seen
    assert np.array_equal(action[:-1, :POSE], state[1:]) and np.array_equal(action[-1, :POSE], state[-1])


def test_cli_refuses_an_existing_bc_dataset_in_one_line(demo, tmp_path):
    existing = tmp_path / "bc"
    existing.mkdir()
    (existing / "mine.txt").write_text("keep")
    proc = _run("learn", "--dataset", str(demo), "--out", str(tmp_path / "p"), "--poses", "ground_truth",
                "--bc-dataset", str(existing), timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "behaviour-cloning dataset exists" in lines[-1] and "--overwrite" in lines[-1]
    assert not (tmp_path / "p").exists() and [p.name for p in existing.iterdir()] == ["mine.txt"]
    proc = _run("learn", "--dataset", str(demo), "--out", str(tmp_path / "p"),
                "--bc-dataset", str(tmp_path / "p" / "bc"), timeout=120)
    assert proc.returncode == 2 and "overlap" in proc.stderr.strip().splitlines()[-1]


def test_a_failure_while_writing_leaves_neither_output(demo, tmp_path, monkeypatch):
    """The BC dataset fails mid-episode (after LeRobot started encoding): no policy folder, no dataset, no partials."""
    from oneshot_lerobot.learn import learn
    from oneshot_lerobot.perception import frames

    real = frames.iter_rgb  # the frames the writer encodes

    def fails_midway(src):
        for i, rgb in real(src):
            if i == 10:
                raise OSError("disk full (injected)")
            yield i, rgb

    monkeypatch.setattr(frames, "iter_rgb", fails_midway)
    with pytest.raises(OSError, match="injected"):
        learn(demo, tmp_path / "policy", poses="ground_truth", bc_dataset=tmp_path / "bc", progress=False)
    assert list(tmp_path.iterdir()) == []
