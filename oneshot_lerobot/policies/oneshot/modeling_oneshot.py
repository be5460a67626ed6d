"""`OneShotPolicy`: a learned skill sequence as a LeRobot `PreTrainedPolicy`, runnable by `lerobot-eval`.

The policy computes actions with one `SkillRuntime` per batch element (one per env of a vector env): the runtime
perceives the reference objects, then runs each skill of the sequence to its goal state (paper section III).
Nothing here is gradient-trained; what `oneshot learn`, self-evaluation and coaching produce are files, and they
live in the policy folder beside LeRobot's own (the folder's schema: `policy_folder.py`).

`model.safetensors` holds one real tensor, the demonstrated tool trajectory (`demo_tool_poses`, world frame,
x y z qx qy qz qw per frame, NaN where perception lost the tool), so that LeRobot's loader has something to load
and a safetensors file that does not belong to the folder's `tracked_poses.npz` is caught.

A folder that is incomplete, from another version, or not a folder at all raises `PolicyFolderError` (one line:
what is missing, where, and what to do).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from ...bags.depth import depth_to_mm
from ...constants import ACTION, ACTION_DIM, OBS_STATE, POLICY_TYPE, STATE_DIM
from . import processor_oneshot  # noqa: F401  (registers the pipeline steps the saved processors name)
from .configuration_oneshot import OneShotConfig
from .policy_folder import (
    CONFIG_FILE,
    RELEARN,
    TRACKED_POSES_FILE,
    WEIGHTS_FILE,
    PolicyFolderError,
    check_format_version,
    check_policy_folder,
    copy_policy_files,
    demo_tool_poses,
    has_preprocessor,
    resolve_policy_folder,
)

BYTE_MAX = 255.0


# ---------------------------------------------------------------------- observations -> runtime inputs
def image_to_hwc_uint8(image: Tensor | np.ndarray) -> np.ndarray:
    """One camera frame as the runtime reads it, uint8 (H, W, 3), from LeRobot's float (3, H, W) in [0, 1]
    (`preprocess_observation`) or an uint8 frame in either channel order."""
    if isinstance(image, np.ndarray):
        image = torch.from_numpy(image)
    image = image.detach()
    if image.ndim != 3:
        raise ValueError(f"a camera frame must have 3 dimensions, got shape {tuple(image.shape)}")
    if image.dtype != torch.uint8:
        image = image.to("cpu", torch.float32).mul(BYTE_MAX).round_().clamp_(0, BYTE_MAX).to(torch.uint8)
    if image.shape[0] == 3 and image.shape[-1] != 3:
        image = image.permute(1, 2, 0)
    return np.ascontiguousarray(image.cpu().numpy())


def depth_to_uint16_mm(depth: Tensor | np.ndarray) -> np.ndarray:
    """One depth frame as uint16 mm (H, W), from what a batch carries under `observation.depth.<camera>`: mm
    (H, W) or (1, H, W) (int32 from the depth unpack step, uint16 from an env, int16 from a legacy dataset), or the
    packed RGB a dataset returns now (float (3, H, W) in [0, 1]). The codec is `bags.depth.depth_to_mm`'s."""
    return depth_to_mm(depth)


# ---------------------------------------------------------------------- the policy
class OneShotPolicy(PreTrainedPolicy):
    """A learned skill sequence executed by `SkillRuntime`s; see the module doc for the folder it lives in."""

    config_class = OneShotConfig
    name = POLICY_TYPE

    def __init__(self, config: OneShotConfig, policy_folder: str | Path | None = None, **kwargs: Any) -> None:
        """`policy_folder`: where the skill files are (`from_pretrained` passes it). Without one the policy exists
        (LeRobot builds policies from a config) but cannot act: load it with `OneShotPolicy.from_pretrained`."""
        super().__init__(config)
        config.validate_features()
        self.config: OneShotConfig = config
        self.policy_folder = Path(policy_folder) if policy_folder is not None else None
        self.skill_sequence: dict | None = None
        if self.policy_folder is not None:
            self.skill_sequence = check_policy_folder(self.policy_folder, lerobot_files=False)
            check_format_version(self.policy_folder, config.format_version)
        self.register_buffer("demo_tool_poses", torch.from_numpy(demo_tool_poses(self.policy_folder)))
        self.runtimes: list = []
        if self.policy_folder is not None:
            self.runtimes.append(self._new_runtime())  # fail now, not at the first step, if the runtime refuses it

    # ------------------------------------------------------------------ loading and saving
    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None,
                        force_download: bool = False, resume_download: bool | None = None,
                        proxies: dict | None = None, token: str | bool | None = None,
                        cache_dir: str | Path | None = None, local_files_only: bool = False,
                        revision: str | None = None, strict: bool = False, **kwargs: Any) -> OneShotPolicy:
        """Load a policy folder (local, or a hub repo id: the whole repo is downloaded, skill files included)."""
        folder = resolve_policy_folder(pretrained_name_or_path, revision=revision, cache_dir=cache_dir,
                                       force_download=force_download, token=token, local_files_only=local_files_only)
        check_policy_folder(folder)
        if config is None:
            config = PreTrainedConfig.from_pretrained(folder, **kwargs)
        if not isinstance(config, OneShotConfig):
            raise PolicyFolderError(f"{folder / CONFIG_FILE}: a {type(config).__name__}, not a OneShotConfig")
        check_format_version(folder, config.format_version)
        kwargs.pop("cli_overrides", None)
        try:
            return super().from_pretrained(folder, config=config, strict=strict, policy_folder=folder, **kwargs)
        except RuntimeError as exc:  # load_state_dict: the safetensors' demo trajectory has another shape
            if "size mismatch" not in str(exc):
                raise
            raise PolicyFolderError(f"{folder / WEIGHTS_FILE} does not belong to {folder / TRACKED_POSES_FILE} "
                                    f"(different demonstration): {RELEARN}") from None

    def _save_pretrained(self, save_directory: Path) -> None:
        """config.json + model.safetensors (LeRobot), the skill files, and the processor pipelines: a whole folder."""
        if self.policy_folder is None:
            raise PolicyFolderError(f"{save_directory}: this OneShotPolicy has no skill files to save (it was built "
                                    "from a config alone): load one with OneShotPolicy.from_pretrained(FOLDER)")
        save_directory = Path(save_directory)
        super()._save_pretrained(save_directory)
        copy_policy_files(self.policy_folder, save_directory)
        if not has_preprocessor(save_directory):
            from .processor_oneshot import make_oneshot_pre_post_processors

            for pipeline in make_oneshot_pre_post_processors(self.config):
                pipeline.save_pretrained(save_directory)

    # ------------------------------------------------------------------ runtimes
    def _new_runtime(self):
        from ...skills.runtime import SkillRuntime

        try:
            return SkillRuntime.from_folder(self.policy_folder, mode=self.config.mode, gains=self.config.skill_gains)
        except (ValueError, KeyError, OSError) as exc:
            raise PolicyFolderError(f"{self.policy_folder}: the skill runtime cannot run this folder: {exc}") from None

    def _runtimes_for(self, batch_size: int) -> list:
        if self.policy_folder is None:
            raise PolicyFolderError("this OneShotPolicy has no skill files (it was built from a config alone): "
                                    "load it with OneShotPolicy.from_pretrained(FOLDER) or "
                                    "lerobot-eval --policy.path=FOLDER")
        while len(self.runtimes) < batch_size:
            self.runtimes.append(self._new_runtime())
        return self.runtimes[:batch_size]

    def reset(self) -> None:
        """A new episode for every env of the batch (`lerobot-eval` calls this before each rollout)."""
        for runtime in self.runtimes:
            runtime.reset()

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One action per batch element, float32 (B, 13), on the state's device.

        Reads `observation.state` (B, 20); the camera image `observation.images.<camera>` (B, 3, H, W) in [0, 1]
        only for the runtimes that look at it this step (`needs_image`: the first frames and visual servoing);
        `observation.depth.<camera>` where the batch carries it (mm, or packed RGB from a dataset: `bags/depth.py`).
        """
        state = batch[OBS_STATE]
        batched = state.ndim > 1  # then so is depth: (B, H, W) mm, or (B, 3, H, W) packed from a dataset
        if not batched:
            state = state.unsqueeze(0)
        if state.shape[-1] != STATE_DIM:
            raise ValueError(f"{OBS_STATE} has {state.shape[-1]} values per row, the twin's state has {STATE_DIM}")
        runtimes = self._runtimes_for(state.shape[0])
        states = state.detach().to("cpu", torch.float64).numpy()
        images = batch.get(self.config.image_key)
        depths = batch.get(self.config.depth_key)
        actions = np.empty((len(runtimes), ACTION_DIM), dtype=np.float32)
        for b, runtime in enumerate(runtimes):
            rgb = depth = None
            if runtime.needs_image:
                if images is None:
                    raise KeyError(f"the skill runtime needs the camera now ({runtime.active_skill}) but the batch "
                                   f"has no {self.config.image_key}: keys are {sorted(batch)}")
                rgb = image_to_hwc_uint8(images[b] if images.ndim == 4 else images)
                if depths is not None:
                    depth = depth_to_uint16_mm(depths[b] if depths.ndim == 4 or (batched and depths.ndim == 3)
                                               else depths)
            actions[b] = runtime.act(states[b], rgb, depth)
        return torch.from_numpy(actions).to(state.device)

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """A chunk of one action, (B, 1, 13): the runtime decides step by step from feedback, it plans no chunks."""
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """How far the policy's action is from the batch's `action` (mean squared error, no gradient).

        This policy is not trained by gradient descent (self-evaluation and coaching tune it on the twin), so the
        loss is a measurement, not a training signal: feed the frames of a recorded episode in order (a rollout or
        replay, one env step per call, `reset()` between episodes) and it says how much the policy's actions differ
        from the ones recorded. The call advances the runtimes like `select_action`. A batch without `action`
        is refused: there is nothing to compare with.
        """
        if ACTION not in batch:
            raise KeyError(f"OneShotPolicy.forward compares the policy's action with the batch's {ACTION!r}, and this "
                           f"batch has none (keys: {sorted(batch)}); use select_action to act")
        target = batch[ACTION]
        if target.ndim == 3:  # (B, chunk, 13): compare with the first step
            target = target[:, 0]
        predicted = self.select_action(batch).to(target.device, torch.float32)
        target = target.to(torch.float32)
        squared = (predicted - target) ** 2
        loss = squared.mean()
        info = {
            "mse_position_m2": float(squared[:, 0:3].mean()),
            "mse_quaternion": float(squared[:, 3:7].mean()),
            "mse_wrench": float(squared[:, 7:13].mean()),
            "active_skills": [r.active_skill for r in self.runtimes[: predicted.shape[0]]],
        }
        return loss, info

    def get_optim_params(self) -> list:
        """Nothing to optimize: the policy has no trainable parameters (its one tensor is a buffer)."""
        return list(self.parameters())

    # ------------------------------------------------------------------ for evaluation
    def reports(self) -> list[dict]:
        """Each runtime's report of the episode so far (per-skill outcomes, F/T estimates, perception)."""
        return [runtime.report() for runtime in self.runtimes]


__all__ = ["OneShotPolicy", "PolicyFolderError", "check_policy_folder", "resolve_policy_folder",  # the last 3:
           "image_to_hwc_uint8", "depth_to_uint16_mm"]  # policy_folder's, re-exported for existing importers
