"""Every kind of dataset the project writes opens in LeRobot 0.4.4's own tools (issue 13): `lerobot-dataset-viz`
saves a Rerun recording (.rrd) of an episode, read back here, and `LeRobotDataset` loads the dataset with both
video backends ("pyav", "torchcodec"), the depth decoding to the exact millimetres that were written.

Covered: (a) a demo dataset converted from a small recorded twin bag, checked against the bag's depth messages;
(b) an `oneshot eval` rollouts dataset (two episodes: merged with LeRobot's `aggregate_datasets`), checked against the
depth the policy was given; (c) self-evaluation and (d) coaching rollouts, made with the writer both commands use
(`selfeval.write_rollouts`, with recorded-looking traces: a real run needs a learned policy and minutes of
simulation), which hold no camera; and the rollout writer with the extreme depths (0, 32767, 32768, 65535).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT, small_config
from tests.evaluation import HoldStartPolicy, fake_policy_folder

VIZ = Path(sys.executable).parent / "lerobot-dataset-viz"
BACKENDS = ("pyav", "torchcodec")
DEPTH = "observation.depth.kinect"
RGB = "observation.images.kinect"
VIZ_TIMEOUT_S = 300
VIZ_THREADS = "1"  # torch's thread pool on a busy 2-core machine makes the viewer's per-frame tensor ops ~3x slower
EVAL_EPISODES, EVAL_STEPS = 2, 12
EXTREME_MM = (0, 1, 255, 256, 32767, 32768, 65534, 65535)  # byte edges, int16's sign bit, the top of uint16


# ------------------------------------------------------------------------------------------------ helpers
def _viz(root: Path, repo_id: str, episode: int, out: Path, length: int, entities: set[str]) -> None:
    """Run `lerobot-dataset-viz --save 1` and check its .rrd: one row per frame of the episode for each entity."""
    import rerun as rr

    proc = subprocess.run([str(VIZ), "--repo-id", repo_id, "--root", str(root), "--episode-index", str(episode),
                           "--save", "1", "--output-dir", str(out), "--num-workers", "0"],
                          capture_output=True, text=True, timeout=VIZ_TIMEOUT_S, cwd=REPO_ROOT,
                          env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": VIZ_THREADS})
    assert proc.returncode == 0, proc.stderr[-3000:]
    rrd = out / f"{repo_id.replace('/', '_')}_episode_{episode}.rrd"
    recording = rr.dataframe.load_recording(str(rrd))
    logged = {c.entity_path for c in recording.schema().component_columns()}
    assert {f"/{e}" for e in entities} <= logged, sorted(logged)
    for entity in entities:
        rows = recording.view(index="frame_index", contents=f"/{entity}").select().read_all().num_rows
        assert rows == length, entity


def _load(root: Path, repo_id: str, backend: str):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, video_backend=backend)


def _check_depth(root: Path, repo_id: str, expected: dict[int, np.ndarray]) -> None:
    """With each backend: depth items are LeRobot's usual image (float32 (3, H, W) in [0, 1]) and decode to the
    expected mm; the RGB video decodes to the same picture with both."""
    from oneshot_lerobot.bags.depth import depth_to_mm

    rgb = {}
    for backend in BACKENDS:
        ds = _load(root, repo_id, backend)
        for index, mm in expected.items():
            item = ds[index]
            depth = item[DEPTH]
            assert depth.dtype.is_floating_point and tuple(depth.shape) == (3, *mm.shape), backend
            assert 0.0 <= float(depth.min()) and float(depth.max()) <= 1.0
            assert np.array_equal(depth_to_mm(depth), mm), (backend, index)
        rgb[backend] = ds[max(expected)][RGB]
    assert (rgb["pyav"] - rgb["torchcodec"]).abs().mean() < 0.02


# ------------------------------------------------------------------------------------------------ (a) demo
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A short twin demonstration (160x120 camera, 20 balls), recorded as a bag and converted: (bag, dataset)."""
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.recorder import record_demonstration

    root = tmp_path_factory.mktemp("tools_demo")
    bag = root / "demo_mcap"
    record_demonstration(bag, "mcap", seed=1, n_balls=20, base=small_config(), progress=False)
    out = root / "dataset"
    convert_bags([bag], load_recipe(REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"), out, quiet=True)
    return bag, out


def test_demo_dataset_opens_in_lerobot_tools(demo, tmp_path):
    from oneshot_lerobot.bags.decoders import decode_depth_mm
    from tests.bags.test_convert import S, _bag_series, _held

    bag, root = demo
    info = json.loads((root / "meta" / "info.json").read_text())
    n = info["total_frames"]
    _viz(root, "local/dataset", 0, tmp_path, n, {RGB, DEPTH})
    first = json.loads((root / "meta" / "conversion.json").read_text())["bags"][0]["episodes"][0]["first_frame_stamp_ns"]
    depths = _bag_series(bag, "/camera/depth/image_raw")
    expected = {k: decode_depth_mm(*_held(depths, first + k * S // 30)) for k in (0, n // 2, n - 1)}
    _check_depth(root, "local/dataset", expected)


# ------------------------------------------------------------------------------------------------ (b) eval
class DepthRecordingPolicy(HoldStartPolicy):
    """Holds still and keeps every depth map it is given: frame t of a rollout is the observation of step t."""

    seen: list[np.ndarray] = []

    def select_action(self, batch):
        DepthRecordingPolicy.seen.append(batch[DEPTH][0].numpy().copy())
        return super().select_action(batch)


def depth_recording_factory():
    from oneshot_lerobot.evaluation.runner import PolicyAdapter

    return PolicyAdapter(DepthRecordingPolicy())


@pytest.fixture(scope="module")
def eval_run(tmp_path_factory):
    """Two tiny episodes of `oneshot eval` in this process (one worker): (rollouts root, repo id, depth seen)."""
    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.suite import EvalSuite

    root = tmp_path_factory.mktemp("tools_eval")
    suite = EvalSuite(name="tiny", episodes=EVAL_EPISODES, seed=3, container_shift_m=0.02, ball_count=(25, 35),
                      max_episode_steps=EVAL_STEPS, camera_every=2).validate()
    DepthRecordingPolicy.seen = []
    result = evaluate(fake_policy_folder(root / "policy"), root / "eval", suite=suite, workers=1, backend="process",
                      videos=0, progress=False, policy_factory=depth_recording_factory)
    roll = result.info["oneshot"]["rollouts"]
    return result.out / roll["root"], roll["repo_id"], list(DepthRecordingPolicy.seen)


def test_eval_rollouts_open_in_lerobot_tools(eval_run, tmp_path):
    root, repo_id, seen = eval_run
    assert len(seen) == EVAL_EPISODES * EVAL_STEPS
    _viz(root, repo_id, 1, tmp_path, EVAL_STEPS, {RGB, DEPTH, "action/0", "state/0", "next.reward"})
    _check_depth(root, repo_id, {i: seen[i] for i in (0, EVAL_STEPS - 1, EVAL_STEPS, len(seen) - 1)})
    stats_mm = json.loads((root / "meta" / "info.json").read_text())["features"][DEPTH]["info"]["stats_mm"]
    assert stats_mm["count"] == len(seen)  # the merged dataset's, of both episodes
    assert stats_mm["min"] == min(int(d.min()) for d in seen) and stats_mm["max"] == max(int(d.max()) for d in seen)


def test_rollout_writer_keeps_extreme_depths_exactly(tmp_path):
    """0, values past int16 and the top of uint16 survive the writer and the merge of two episodes."""
    from oneshot_lerobot.constants import ACTION_NAMES, CAMERA, STATE_NAMES
    from oneshot_lerobot.evaluation.rollout_dataset import RolloutWriter, merge_rollouts

    height, width, frames = 48, 64, 3
    rng = np.random.default_rng(0)
    written, parts, hists, rgbs = [], [], [], []
    for episode in range(2):
        writer = RolloutWriter(tmp_path / f"part{episode}", "local/extremes", 30, height, width)
        for t in range(frames):
            depth = rng.integers(0, 1 << 16, (height, width), dtype=np.uint16)
            depth.ravel()[: len(EXTREME_MM)] = EXTREME_MM
            obs = {"agent_pos": np.zeros(len(STATE_NAMES), np.float32), "depth": {CAMERA: depth},
                   "pixels": {CAMERA: rng.integers(0, 256, (height, width, 3), dtype=np.uint8)}}
            writer.add(obs, np.zeros(len(ACTION_NAMES)), 0.0, t == frames - 1, False, -1)
            written.append(depth)
        writer.save_episode()
        writer.finalize()
        parts.append(writer.root)
        hists.append(writer.histogram)
        rgbs.append(writer.image_stats)
    root = merge_rollouts(parts, tmp_path / "rollouts", "local/extremes", hists, rgbs, {"episodes": []})
    _check_depth(root, "local/extremes", dict(enumerate(written)))
    stats_mm = json.loads((root / "meta" / "info.json").read_text())["features"][DEPTH]["info"]["stats_mm"]
    assert (stats_mm["min"], stats_mm["max"], stats_mm["count"]) == (0, 65535, len(written))


# ------------------------------------------------------------------------------------------------ (c, d) trials
def _trial_rollouts(root: Path, kind: str) -> tuple[str, list[int]]:
    """A self-evaluation or coaching rollouts dataset as those commands write it: (repo id, steps per trial)."""
    from oneshot_lerobot.constants import ACTION_NAMES, COACH_META_FILE, STATE_NAMES
    from oneshot_lerobot.evaluation.selfeval import write_rollouts

    steps = [5, 7]
    rng = np.random.default_rng(1)
    traces = [[{"state": rng.normal(size=len(STATE_NAMES)), "action": rng.normal(size=len(ACTION_NAMES)),
                "skill": "scoop"} for _ in range(n)] for n in steps]
    rows = [{"trial": i, "reward": -float(i), "reached": i == 1} for i in range(len(steps))]
    meta = {"policy": "policy", "bootstrap": "rft", "trials": rows}
    if kind == "selfeval":
        write_rollouts(root, traces, rows, meta, ["scoop"])
        return "local/oneshot_selfeval", steps
    write_rollouts(root, traces, rows, meta, ["scoop"], meta_file=COACH_META_FILE, repo_id="local/oneshot_coach",
                   task="coaching: deliver 8 g", provenance=["policy: `policy`"])
    return "local/oneshot_coach", steps


@pytest.mark.parametrize("kind", ["selfeval", "coach"])
def test_trial_rollouts_open_in_lerobot_tools(tmp_path, kind):
    root = tmp_path / kind / "rollouts"
    repo_id, steps = _trial_rollouts(root, kind)
    _viz(root, repo_id, 1, tmp_path / "viz", steps[1], {"action/0", "state/0", "next.reward", "next.done"})
    for backend in BACKENDS:
        ds = _load(root, repo_id, backend)
        assert ds.meta.total_episodes == len(steps) and len(ds) == sum(steps)
        assert float(ds[len(ds) - 1]["next.reward"]) == -1.0
