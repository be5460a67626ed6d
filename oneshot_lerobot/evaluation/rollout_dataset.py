"""The rollout dataset of an evaluation: every episode as a LeRobot v3.0 episode, one per trial.

Layout (DESIGN.md section 3, "Rollout datasets"): the same observation features the twin produces
(`observation.state`, `observation.images.kinect` as video, `observation.depth.kinect` lossless, exact mm packed into
an RGB PNG as `bags/depth.py` stores it), the `action` actually sent, `next.reward` (g delivered in the step), `next.done`,
`next.success`, and `skill.index`: the skill active when the action was chosen, an index into the vocabulary stored
in `meta/eval.json` (-1 = no skill active). Frame t pairs the observation the policy saw with the action it sent
and the reward, done and success that followed, LeRobot's convention.

Why one small dataset per episode, merged at the end: episodes run in parallel processes, and frames (RGB + depth,
~1.5 MB each at 640x480) are too big to ship back to one writer. Each worker writes its episode's dataset, and
`merge_rollouts` joins them in episode order with LeRobot's `aggregate_datasets`, so the result does not depend on
the number of workers.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..bags.depth import DepthHistogram, depth_feature, depth_frame_value, write_depth_stats
from ..constants import (
    ACTION,
    ACTION_NAMES,
    CAMERA,
    DEFAULT_TASK,
    DEPTH_KEY,
    DONE,
    EVAL_META_FILE,
    OBS_STATE,
    REWARD,
    RGB_KEY,
    SKILL_INDEX,
    STATE_NAMES,
    SUCCESS,
)
from ..dataset_io.writing import (
    ImageStats,
    merge_datasets,
    stop_dataset_writers,
    wait_for_encoder,
    write_dataset_card,
    write_image_stats,
)

STATE_KEY = OBS_STATE
SKILL_KEY = SKILL_INDEX
NO_SKILL = -1
DEFAULT_VCODEC = "libsvtav1"
DEPTH_WRITER_THREADS = 1  # PNG encoding of the packed depth beside the rollout


def rollout_features(height: int, width: int) -> dict[str, dict]:
    """The LeRobot features of a rollout episode for a camera of `height` x `width` pixels."""
    return {
        STATE_KEY: {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)},
        RGB_KEY: {"dtype": "video", "shape": (height, width, 3), "names": ["height", "width", "channels"]},
        DEPTH_KEY: depth_feature(height, width),
        ACTION: {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
        REWARD: {"dtype": "float32", "shape": (1,), "names": ["delivered_g"]},
        DONE: {"dtype": "bool", "shape": (1,), "names": ["done"]},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": ["success"]},
        SKILL_KEY: {"dtype": "int64", "shape": (1,), "names": ["skill"]},
    }


class RolloutWriter:
    """Writes one or more episodes into a new LeRobot dataset at `root` (which must not exist)."""

    def __init__(self, root: Path, repo_id: str, fps: int, height: int, width: int, *, task: str = DEFAULT_TASK,
                 vcodec: str = DEFAULT_VCODEC) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.root = Path(root)
        self.task = task
        self.histogram = DepthHistogram()
        self.image_stats = ImageStats()
        self.frames = 0
        self.ds = LeRobotDataset.create(repo_id, fps, rollout_features(height, width), root=self.root,
                                        robot_type="baxter_twin", use_videos=True, vcodec=vcodec,
                                        streaming_encoding=True, image_writer_threads=DEPTH_WRITER_THREADS)

    def add(self, obs: dict, action: np.ndarray, reward: float, done: bool, success: bool, skill_index: int) -> None:
        """One frame: the observation the action was chosen from, the action, and what followed it."""
        depth = obs["depth"][CAMERA]
        self.histogram.add(depth)
        self.image_stats.add(obs["pixels"][CAMERA])
        wait_for_encoder(self.ds)  # back-pressure: never let LeRobot drop a frame
        self.ds.add_frame({
            STATE_KEY: np.asarray(obs["agent_pos"], dtype=np.float32),
            RGB_KEY: obs["pixels"][CAMERA],
            DEPTH_KEY: depth_frame_value(depth),
            ACTION: np.asarray(action, dtype=np.float32),
            REWARD: np.array([reward], dtype=np.float32),
            DONE: np.array([bool(done)]),
            SUCCESS: np.array([bool(success)]),
            SKILL_KEY: np.array([int(skill_index)], dtype=np.int64),
            "task": self.task,
        })
        self.frames += 1

    def save_episode(self) -> None:
        self.ds.save_episode()

    def finalize(self) -> None:
        """Mandatory: writes the parquet footers (without it the dataset does not load), then exact depth statistics
        (the packed image's in meta/stats.json, mm in the feature's info: `bags/depth.py`) and true RGB ones
        (LeRobot 0.4.4's streaming encoder writes an RGB std of ~0: `dataset_io.writing`)."""
        self.ds.finalize()
        write_depth_stats(self.root, {DEPTH_KEY: self.histogram})
        write_image_stats(self.root, {RGB_KEY: self.image_stats})

    def abort(self) -> None:
        """Stop LeRobot's encoder and image-writer threads so nothing writes into a folder about to be removed."""
        stop_dataset_writers(self.ds)


def merge_rollouts(parts: Sequence[Path], out: Path, repo_id: str, histograms: Sequence[DepthHistogram],
                   image_stats: Sequence[ImageStats], eval_meta: dict[str, Any]) -> Path:
    """Join one-episode datasets (in the order given) into the dataset `out`, with exact depth (packed image and mm)
    and RGB statistics, the evaluation's metadata in `meta/eval.json` and a dataset card. The parts are consumed."""
    out = Path(out)
    if len(parts) == 1:
        Path(parts[0]).rename(out)
    else:
        merge_datasets(parts, out, repo_id)
        for p in parts:
            shutil.rmtree(p, ignore_errors=True)
    merged = DepthHistogram()
    for h in histograms:
        merged.merge(h)
    write_depth_stats(out, {DEPTH_KEY: merged})
    rgb = ImageStats()
    for stats in image_stats:
        rgb.merge(stats)
    write_image_stats(out, {RGB_KEY: rgb})
    from .._util import json_default

    (out / EVAL_META_FILE).write_text(json.dumps(eval_meta, indent=1, default=json_default))
    write_dataset_card(out, repo_id=repo_id, provenance=rollout_provenance(eval_meta),
                       description=f"Rollouts of a one-shot policy on the MuJoCo twin (`oneshot eval`): "
                                   f"{len(eval_meta.get('episodes', []))} episode(s), one per trial.",
                       tags=("rollouts", "mujoco-twin"))
    return out


def rollout_provenance(eval_meta: dict[str, Any]) -> list[str]:
    """The card's provenance lines of a rollout dataset: the policy, mode, suite, and each episode's outcome."""
    lines = [f"policy: `{eval_meta.get('policy')}` (mode `{eval_meta.get('mode')}`)",
             f"made by {eval_meta.get('tool')}; per-episode metadata in `{EVAL_META_FILE}`"]
    suite = eval_meta.get("suite") or {}
    if suite:
        lines.append("suite: " + ", ".join(f"{k}={v}" for k, v in suite.items() if k not in ("description",)))
    for ep in eval_meta.get("episodes", []):
        lines.append(f"  episode {ep.get('episode_index')}: seed {ep.get('seed')}, {ep.get('n_balls')} balls, "
                     f"transferred {ep.get('transferred_g')} g, spilled {ep.get('spilled_g')} g, "
                     f"success {ep.get('success')}")
    return lines


def skill_vocabulary(extra: Sequence[str] = ()) -> list[str]:
    """The a priori skill library's names (paper section III), then any other name the policy uses, in order."""
    from ..pik.classifier import SKILLS

    vocab = list(SKILLS)
    for name in extra:
        if name and name not in vocab:
            vocab.append(name)
    return vocab
