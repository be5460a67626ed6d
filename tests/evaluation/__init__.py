"""Tests of `oneshot eval`. The scripted policy here is importable by worker processes (they are spawned, so what
they run must be importable by name)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SMALL_WIDTH, SMALL_HEIGHT, SMALL_F = 160, 120, 525.0 / 4  # a quarter-size Kinect: cheap to render and encode
NOMINAL_SOURCE = (0.03, 0.12)
NOMINAL_TARGET = (0.01, -0.14)


class HoldStartPolicy:
    """Holds the TCP where the episode started (zero wrench): the trivial policy, with LeRobot's call shape."""

    def reset(self) -> None:
        self.hold = None

    def select_action(self, batch):
        import torch

        state = batch["observation.state"][0].numpy()
        assert "observation.depth.kinect" in batch and batch["observation.images.kinect"].ndim == 4
        if self.hold is None:
            self.hold = state[7:14].copy()
        return torch.from_numpy(np.concatenate([self.hold, np.zeros(6)]).astype(np.float32))[None]


def hold_factory():
    from oneshot_lerobot.evaluation.runner import PolicyAdapter

    return PolicyAdapter(HoldStartPolicy())


def fake_policy_folder(root: Path) -> Path:
    """What eval reads from a policy folder besides the policy itself: the demo's container poses and camera."""
    root.mkdir(parents=True, exist_ok=True)
    n = 9
    src = np.tile([*NOMINAL_SOURCE, 0.0, 0, 0, 0, 1.0], (n, 1))
    tgt = np.tile([*NOMINAL_TARGET, 0.0, 0, 0, 0, 1.0], (n, 1))
    src[0, :2] = np.nan  # a frame perception lost: the median ignores it
    np.savez(root / "tracked_poses.npz", tool=src, object_source=src, object_target=tgt)
    K = [[SMALL_F, 0, (SMALL_WIDTH - 1) / 2], [0, SMALL_F, (SMALL_HEIGHT - 1) / 2], [0, 0, 1]]
    (root / "camera.json").write_text(json.dumps({"width": SMALL_WIDTH, "height": SMALL_HEIGHT, "K": K}))
    from oneshot_lerobot.policies.oneshot.policy_folder import SKILL_SEQUENCE_FORMAT

    sequence = {"format": SKILL_SEQUENCE_FORMAT, "skills": [{"skill": "scoop"}, {"skill": "pour_custom"}]}
    (root / "skill_sequence.json").write_text(json.dumps(sequence))
    return root
