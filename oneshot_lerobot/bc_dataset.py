"""The demonstration as a behaviour-cloning LeRobot v3.0 dataset (`oneshot learn --bc-dataset DIR`).

Why: a converted demonstration holds what the sensors recorded (RGB-D, the twin's ground truth) but neither an
`observation.state` nor an `action`, so LeRobot's trainers (ACT, diffusion) and third-party dataset checks call it
untrainable. `learn` knows both: the tracked tool pose is the state, and the next frame's pose, as the twin's 13-D
action, is what the demonstrator commanded. The segmentation `learn` inferred rides along per frame, so LeRobot's
viewer (`lerobot-dataset-viz`) shows where each skill starts and where the physical interaction keypoints are.

One episode, the demonstration's fps and frame count. Frame t is the observation at t and the action sent at t
(LeRobot's convention):

- `observation.state` (7, float32, `TOOL_POSE_NAMES`): the tracked tool pose at t, world frame, quaternion w first;
  frames the tracker lost are bridged and quaternions kept on one hemisphere, exactly as the replay baseline does;
- `action` (13, float32, `ACTION_NAMES`): the tool pose at t + 1 as the twin's action (TCP target pose, zero wrench),
  the last frame repeating itself: row t is the replay baseline's action at step t + 1 (`replay_actions`: one
  function for both, so they cannot drift apart);
- `observation.images.<camera>`: the demonstration's RGB frames, decoded and re-encoded as LeRobot video;
- `skill.index` (int64): the skill class of the segment t lies in, an index into `skill_vocabulary` (the rollout
  datasets' vocabulary, kept in `meta/demonstration.json`), NO_SKILL outside every segment;
- `segment.index` (int64): the position in the skill sequence of that segment, NO_SKILL outside;
- `pik` (bool): t is a physical interaction keypoint (a segment boundary `learn` found).

Everything comes from the policy folder `learn` wrote (tracked_poses.npz, skill_sequence.json, learn_report.json)
and from the demonstration's video, so the dataset shows exactly what the policy learned. It is written with LeRobot's
own writer into a hidden sibling and renamed into place when complete (`outputs.atomic_output`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from ._util import json_default_lenient
from .constants import (
    ACTION,
    ACTION_NAMES,
    BC_META_FILE,
    DEFAULT_TASK,
    OBS_STATE,
    PIK,
    SEGMENT_INDEX,
    SKILL_INDEX,
    TOOL_POSE_NAMES,
    image_key,
)
from .errors import OneShotError
from .outputs import atomic_output

BC_FORMAT = "oneshot-lerobot demonstration bc v1"
NO_SKILL = -1  # skill.index / segment.index of a frame outside every segment (as in the rollout datasets)
POSE_DIM = len(TOOL_POSE_NAMES)  # 7: the state, and the pose part of the action
OUTPUT_WHAT = "behaviour-cloning dataset"
CARD_TAGS = ("demonstration", "behaviour-cloning")


class BCDatasetError(OneShotError, ValueError):
    """A policy folder and a demonstration that do not fit together (another episode, another frame count)."""


@dataclass(frozen=True)
class FrameLabels:
    """The learned segmentation, one value per frame of the demonstration."""

    skill_index: np.ndarray  # (n,) int64, into the vocabulary; NO_SKILL outside every segment
    segment_index: np.ndarray  # (n,) int64, position in the skill sequence; NO_SKILL outside
    pik: np.ndarray  # (n,) bool


@dataclass(frozen=True)
class BCDatasetResult:
    root: Path
    frames: int
    fps: int
    seconds: float

    def summary(self) -> dict[str, Any]:
        """What `learn_report.json` records of it."""
        return {"root": str(self.root.resolve()), "frames": self.frames, "fps": self.fps, "seconds": self.seconds}


def bc_features(height: int, width: int, camera: str) -> dict[str, dict]:
    """The LeRobot features of the behaviour-cloning dataset for a camera of `height` x `width` pixels."""
    return {
        OBS_STATE: {"dtype": "float32", "shape": (POSE_DIM,), "names": list(TOOL_POSE_NAMES)},
        image_key(camera): {"dtype": "video", "shape": (height, width, 3), "names": ["height", "width", "channels"]},
        ACTION: {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
        SKILL_INDEX: {"dtype": "int64", "shape": (1,), "names": ["skill"]},
        SEGMENT_INDEX: {"dtype": "int64", "shape": (1,), "names": ["segment"]},
        PIK: {"dtype": "bool", "shape": (1,), "names": ["keypoint"]},
    }


def states_and_actions(tool_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(state (n, 7), action (n, 13)) float32 of a demonstrated tool trajectory (n, 7) x y z qx qy qz qw: the replay
    baseline's actions, whose pose part is the (bridged) pose at t, and the one of t + 1 as the action at t."""
    from .skills.runtime import replay_actions

    replay = replay_actions(tool_xyzw)
    return replay[:, :POSE_DIM].copy(), np.concatenate([replay[1:], replay[-1:]])


def frame_labels(sequence, keypoint_frames: list[int], n: int, vocabulary: list[str]) -> FrameLabels:
    """Per-frame labels of a `SkillSequence`'s demonstrated segments (transition skills have no frames) and of the
    keypoints' frames."""
    skill = np.full(n, NO_SKILL, dtype=np.int64)
    position = np.full(n, NO_SKILL, dtype=np.int64)
    for i, spec in enumerate(sequence.skills):
        if spec.segment is not None:
            span = slice(max(spec.segment.frame_start, 0), min(spec.segment.frame_end, n))
            skill[span] = vocabulary.index(spec.skill)
            position[span] = i
    pik = np.zeros(n, dtype=bool)
    pik[[k for k in keypoint_frames if 0 <= k < n]] = True
    return FrameLabels(skill, position, pik)


def write_bc_dataset(policy: Path, dataset: Path, out: Path, *, episode: int | None = None, overwrite: bool = False,
                     repo_id: str | None = None, policy_label: Path | None = None) -> BCDatasetResult:
    """Write the behaviour-cloning dataset of the demonstration `policy` was learned from (`dataset`, `episode`:
    default the sequence's own) at `out`. `policy_label`: the folder to name in the metadata, when `policy` is
    still a staging folder (`learn` writes this before renaming the policy folder into place)."""
    from .evaluation.rollout_dataset import skill_vocabulary
    from .perception.frames import episode_source
    from .policies.oneshot import policy_folder as pf

    t0 = time.perf_counter()
    policy, dataset, out = Path(policy), Path(dataset), Path(out)
    sequence = pf.read_skill_sequence(policy)
    episode = sequence.episode_index if episode is None else episode
    if episode is None:
        raise BCDatasetError(f"{policy / pf.SKILL_SEQUENCE_FILE}: names no demonstration episode: pass --episode")
    if sequence.episode_index is not None and sequence.episode_index != episode:
        raise BCDatasetError(f"{policy}: learned from episode {sequence.episode_index}, not episode {episode}")
    src = episode_source(dataset, episode)
    tool = pf.read_tracked_poses(policy)[pf.TOOL_KEY]
    if len(tool) != src.length:
        raise BCDatasetError(f"{policy / pf.TRACKED_POSES_FILE}: {len(tool)} tool poses, but episode {episode} of "
                             f"{dataset} has {src.length} frames: learn again from this dataset")
    report = _learn_report(policy)
    vocabulary = skill_vocabulary(sequence.names)
    labels = frame_labels(sequence, _keypoint_frames(report, sequence), src.length, vocabulary)
    state, action = states_and_actions(tool)
    meta = {
        "format": BC_FORMAT,
        "tool": f"oneshot-lerobot {__version__}",
        "source": {"dataset": str(dataset.resolve()), "episode_index": episode, "frames": src.length,
                   "fps": src.fps, "camera": src.camera},
        "policy": str(Path(policy_label or policy).resolve()),
        "pose_source": sequence.pose_source,
        "skill_vocabulary": vocabulary,
        "no_skill": NO_SKILL,
        "segments": [{"segment_index": i, "skill": s.skill, "skill_index": vocabulary.index(s.skill),
                      "frame_start": s.segment.frame_start, "frame_end": s.segment.frame_end}
                     for i, s in enumerate(sequence.skills) if s.segment is not None],
        "keypoints": report.get("keypoints", []),
        "bridged_frames": int((~np.all(np.isfinite(tool), axis=1)).sum()),
        "features": {OBS_STATE: "tracked tool pose at t (lost frames bridged with the last seen pose)",
                     ACTION: "tool pose at t+1 as the twin's action (TCP target, zero wrench): the replay baseline's "
                             "action at step t+1; the last frame repeats"},
    }
    repo_id = repo_id or f"local/{out.name}"
    with atomic_output(out, overwrite=overwrite, what=OUTPUT_WHAT) as staged:
        _write_episode(staged, repo_id, src, _task(src, sequence), state, action, labels)
        meta["seconds"] = round(time.perf_counter() - t0, 2)
        (staged / BC_META_FILE).write_text(json.dumps(meta, indent=1, default=json_default_lenient))
        _write_card(staged, repo_id, meta)
    return BCDatasetResult(out, src.length, int(src.meta.fps), meta["seconds"])


def _write_episode(root: Path, repo_id: str, src, task: str, state: np.ndarray, action: np.ndarray,
                   labels: FrameLabels) -> None:
    """The one episode, through LeRobot's `create` / `add_frame` / `save_episode` / `finalize`, with true RGB
    statistics (`dataset_io.writing.ImageStats`: LeRobot 0.4.4's streaming encoder writes an RGB std of ~0)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from .dataset_io.writing import (
        ImageStats,
        quiet_libraries,
        stop_dataset_writers,
        wait_for_encoder,
        write_image_stats,
    )
    from .evaluation.rollout_dataset import DEFAULT_VCODEC
    from .perception.frames import iter_rgb

    quiet_libraries()  # the statistics' bool-to-uint8 notice (the keypoint flag) and `datasets`' Map bar
    height, width = src.meta.features[src.rgb_key]["shape"][:2]
    rgb_key = image_key(src.camera)
    stats = ImageStats()
    ds = LeRobotDataset.create(repo_id, int(src.meta.fps), bc_features(height, width, src.camera), root=root,
                               robot_type=src.meta.robot_type, use_videos=True, vcodec=DEFAULT_VCODEC,
                               streaming_encoding=True)
    try:
        for t, rgb in iter_rgb(src):
            stats.add(rgb)
            wait_for_encoder(ds)  # back-pressure: never let LeRobot drop a frame
            ds.add_frame({
                OBS_STATE: state[t],
                rgb_key: rgb,
                ACTION: action[t],
                SKILL_INDEX: labels.skill_index[t:t + 1],
                SEGMENT_INDEX: labels.segment_index[t:t + 1],
                PIK: labels.pik[t:t + 1],
                "task": task,
            })
        ds.save_episode()
        ds.finalize()
    except BaseException:
        stop_dataset_writers(ds)
        raise
    write_image_stats(root, {rgb_key: stats})


def _task(src, sequence) -> str:
    """The demonstration episode's own task string (LeRobot's episodes table), else the sequence's."""
    tasks = src.meta.episodes[src.episode].get("tasks") or []
    return str(tasks[0]) if len(tasks) else (sequence.task or DEFAULT_TASK)


def _learn_report(policy: Path) -> dict:
    from .policies.oneshot import policy_folder as pf

    path = Path(policy) / pf.LEARN_REPORT_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def _keypoint_frames(report: dict, sequence) -> list[int]:
    """The PIKs' frames as `learn` recorded them; for a folder without its report, the segment boundaries (the
    segments are cut at the PIKs)."""
    if "keypoints" in report:
        return [int(k["frame"]) for k in report["keypoints"]]
    return [s.segment.frame_start for s in sequence.skills if s.segment is not None and s.segment.frame_start > 0]


def _write_card(root: Path, repo_id: str, meta: dict) -> None:
    from .dataset_io.writing import write_dataset_card

    source = meta["source"]
    segments = ", ".join(f"{s['skill']} {s['frame_start']}-{s['frame_end']}" for s in meta["segments"])
    write_dataset_card(root, repo_id=repo_id, tags=CARD_TAGS,
                       description="One demonstration as a behaviour-cloning dataset (`oneshot learn --bc-dataset`): "
                                   f"`{OBS_STATE}` is the tracked tool pose, `{ACTION}` the next frame's pose as the "
                                   f"twin's 13-D action; `{SKILL_INDEX}`, `{SEGMENT_INDEX}` and `{PIK}` carry the "
                                   "learned segmentation.",
                       provenance=[f"demonstration: `{source['dataset']}` episode {source['episode_index']} "
                                   f"({source['frames']} frames at {source['fps']:g} fps)",
                                   f"policy folder: `{meta['policy']}` (poses from {meta['pose_source']})",
                                   f"segments (frames): {segments}",
                                   f"made by {meta['tool']}; vocabulary and segments in `{BC_META_FILE}`"])
