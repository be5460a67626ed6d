"""`OneShotPolicy`: a learned skill sequence as a LeRobot `PreTrainedPolicy`, runnable by `lerobot-eval`.

The policy computes actions with one `SkillRuntime` per batch element (one per env of a vector env): the runtime
perceives the reference objects, then runs each skill of the sequence to its goal state (paper section III).
Nothing here is gradient-trained; what `oneshot learn`, self-evaluation and coaching produce are files, and they
live in the policy folder beside LeRobot's own:

    config.json, model.safetensors                      LeRobot (`save_pretrained`)
    policy_preprocessor.json, policy_postprocessor.json LeRobot processor pipelines
    skill_sequence.json, objects.yaml, camera.json,     the skill files the runtime reads
    tracked_poses.npz, skill_classifier.joblib (+ .txt),
    learn_report.json, timeline.png, tracking/, qtables/

`model.safetensors` holds one real tensor, the demonstrated tool trajectory (`demo_tool_poses`, world frame,
x y z qx qy qz qw per frame, NaN where perception lost the tool), so that LeRobot's loader has something to load
and a safetensors file that does not belong to the folder's `tracked_poses.npz` is caught.

A folder that is incomplete, from another version, or not a folder at all raises `PolicyFolderError` (one line:
what is missing, where, and what to do).
"""

from __future__ import annotations

from ...errors import OneShotError

import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from huggingface_hub.constants import CONFIG_NAME, SAFETENSORS_SINGLE_FILE
from torch import Tensor

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE, POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

from ...learn import (CAMERA_FILE, CLASSIFIER_FILE, CLASSIFIER_TEXT, OBJECTS_COPY, REPORT_FILE, SKILL_SEQUENCE_FILE,
                      TIMELINE_FILE, TRACKED_POSES_FILE)
from .configuration_oneshot import ACTION_DIM, FORMAT_VERSION, POLICY_TYPE, STATE_DIM, OneShotConfig

SKILL_SEQUENCE_FORMAT = "oneshot-lerobot skill sequence v1"
# what a policy folder holds besides LeRobot's files, copied by save_pretrained (the first four are required)
REQUIRED_FILES = (SKILL_SEQUENCE_FILE, OBJECTS_COPY, CAMERA_FILE, TRACKED_POSES_FILE)
OPTIONAL_FILES = (CLASSIFIER_FILE, CLASSIFIER_TEXT, REPORT_FILE, TIMELINE_FILE)
SKILL_FOLDERS = ("tracking", "qtables")
PROCESSOR_PREFIXES = (POLICY_PREPROCESSOR_DEFAULT_NAME, POLICY_POSTPROCESSOR_DEFAULT_NAME)
POSE_WIDTH = 7  # x y z qx qy qz qw
BYTE_MAX = 255.0
UINT16_MAX = 65535
RELEARN = "re-run `oneshot learn --dataset DATASET --out FOLDER` to write a complete policy folder"
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


class PolicyFolderError(OneShotError, ValueError):
    """A policy folder that cannot be loaded or saved: incomplete, from another version, or not a folder."""


# ---------------------------------------------------------------------- the policy folder
def required_files() -> tuple[str, ...]:
    """The files the runtime needs (its own list where it has one, plus ours)."""
    try:
        from ...skills.runtime import PolicyFolderFiles
    except ImportError:
        return REQUIRED_FILES
    return tuple(dict.fromkeys((*PolicyFolderFiles.REQUIRED, *REQUIRED_FILES)))


def resolve_policy_folder(path_or_repo_id: str | Path, *, revision: str | None = None,
                          cache_dir: str | Path | None = None, force_download: bool = False,
                          token: str | bool | None = None, local_files_only: bool = False) -> Path:
    """A local policy folder, or a hub repo id downloaded whole (`snapshot_download`: the skill files too)."""
    text = str(path_or_repo_id)
    path = Path(text).expanduser()
    if path.exists():
        if not path.is_dir():
            raise PolicyFolderError(f"{path} is not a folder: pass the policy folder `oneshot learn` wrote "
                                    f"(it holds {SKILL_SEQUENCE_FILE}, {CONFIG_NAME}, ...)")
        return path
    if not _REPO_ID.match(text) or text.startswith((".", "/", "~")):
        raise PolicyFolderError(f"{path}: no such policy folder (and not a hub repo id): {RELEARN}")
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError
    from huggingface_hub.utils import HFValidationError

    try:
        local = snapshot_download(text, revision=revision, cache_dir=cache_dir, force_download=force_download,
                                  token=token, local_files_only=local_files_only)
    except (HfHubHTTPError, LocalEntryNotFoundError, HFValidationError, OSError) as exc:
        raise PolicyFolderError(f"{text}: no such local policy folder, and the hub repo could not be downloaded "
                                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                                "check the path or repo id (offline: HF_HUB_OFFLINE=1 uses only the cache)") from None
    return Path(local)


def check_policy_folder(folder: Path, *, lerobot_files: bool = True) -> dict:
    """Refuse a folder the runtime cannot run; return its skill sequence. `lerobot_files`: also config + weights."""
    folder = Path(folder)
    if not folder.is_dir():
        raise PolicyFolderError(f"{folder} is not a folder: pass the policy folder `oneshot learn` wrote")
    needed = list(required_files()) + ([CONFIG_NAME, SAFETENSORS_SINGLE_FILE] if lerobot_files else [])
    missing = [name for name in needed if not (folder / name).is_file()]
    if missing:
        raise PolicyFolderError(f"{folder}: policy folder lacks {', '.join(missing)}: {RELEARN}")
    if lerobot_files:
        try:
            config = json.loads((folder / CONFIG_NAME).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PolicyFolderError(f"{folder / CONFIG_NAME}: not JSON ({exc}): {RELEARN}") from None
        if config.get("type") != POLICY_TYPE:
            raise PolicyFolderError(f"{folder / CONFIG_NAME}: policy type {config.get('type')!r}, not "
                                    f"{POLICY_TYPE!r}: this is not a one-shot policy folder")
        _check_version(folder, config.get("format_version"))
    try:
        sequence = json.loads((folder / SKILL_SEQUENCE_FILE).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFolderError(f"{folder / SKILL_SEQUENCE_FILE}: not JSON ({exc}): {RELEARN}") from None
    if not isinstance(sequence, dict) or sequence.get("format") != SKILL_SEQUENCE_FORMAT:
        found = sequence.get("format") if isinstance(sequence, dict) else type(sequence).__name__
        raise PolicyFolderError(f"{folder / SKILL_SEQUENCE_FILE}: format {found!r} is not {SKILL_SEQUENCE_FORMAT!r} "
                                f"(another version of oneshot-lerobot wrote it): {RELEARN}")
    if not sequence.get("skills"):
        raise PolicyFolderError(f"{folder / SKILL_SEQUENCE_FILE}: the skill sequence is empty: {RELEARN}")
    return sequence


def _check_version(folder: Path, version: Any) -> None:
    if version != FORMAT_VERSION:
        raise PolicyFolderError(f"{folder / CONFIG_NAME}: format_version {version!r}, this oneshot-lerobot reads "
                                f"{FORMAT_VERSION}: {RELEARN}, or use the oneshot-lerobot version that wrote it")


def _demo_tool_poses(folder: Path | None) -> np.ndarray:
    if folder is None:
        return np.zeros((0, POSE_WIDTH), dtype=np.float32)
    path = folder / TRACKED_POSES_FILE
    try:
        with np.load(path) as z:
            tool = np.asarray(z["tool"], dtype=np.float32)
    except (OSError, KeyError, ValueError) as exc:
        raise PolicyFolderError(f"{path}: no readable 'tool' trajectory ({exc}): {RELEARN}") from None
    if tool.ndim != 2 or tool.shape[1] != POSE_WIDTH:
        raise PolicyFolderError(f"{path}: 'tool' has shape {tool.shape}, expected (frames, {POSE_WIDTH}): {RELEARN}")
    return tool


def folder_entries(folder: Path) -> list[str]:
    """The names under `folder` a policy folder carries (skill files, their folders, processor files)."""
    names = [n for n in (*required_files(), *OPTIONAL_FILES) if (folder / n).is_file()]
    names += [n for n in SKILL_FOLDERS if (folder / n).is_dir()]
    names += sorted(p.name for p in folder.iterdir() if p.is_file() and p.name.startswith(PROCESSOR_PREFIXES))
    return list(dict.fromkeys(names))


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
    """One depth frame, (H, W) or (1, H, W), in mm (uint16, int16 as LeRobot datasets return it, int32, float)."""
    arr = depth.detach().cpu().numpy() if isinstance(depth, Tensor) else np.asarray(depth)
    if arr.ndim == 3:
        arr = arr[0]
    if arr.ndim != 2:
        raise ValueError(f"a depth frame must be (H, W) or (1, H, W), got shape {arr.shape}")
    if arr.dtype == np.uint16:
        return np.ascontiguousarray(arr)
    if arr.dtype == np.int16:
        return np.ascontiguousarray(arr).view(np.uint16)
    return np.clip(np.rint(arr), 0, UINT16_MAX).astype(np.uint16)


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
            _check_version(self.policy_folder, config.format_version)
        self.register_buffer("demo_tool_poses", torch.from_numpy(_demo_tool_poses(self.policy_folder)))
        self.runtimes: list = []
        if self.policy_folder is not None:
            self.runtimes.append(self._new_runtime())  # fail now, not at the first step, if the runtime refuses it

    # ------------------------------------------------------------------ loading and saving
    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None,
                        force_download: bool = False, resume_download: bool | None = None,
                        proxies: dict | None = None, token: str | bool | None = None,
                        cache_dir: str | Path | None = None, local_files_only: bool = False,
                        revision: str | None = None, strict: bool = False, **kwargs: Any) -> "OneShotPolicy":
        """Load a policy folder (local, or a hub repo id: the whole repo is downloaded, skill files included)."""
        folder = resolve_policy_folder(pretrained_name_or_path, revision=revision, cache_dir=cache_dir,
                                       force_download=force_download, token=token, local_files_only=local_files_only)
        check_policy_folder(folder)
        if config is None:
            config = PreTrainedConfig.from_pretrained(folder, **kwargs)
        if not isinstance(config, OneShotConfig):
            raise PolicyFolderError(f"{folder / CONFIG_NAME}: a {type(config).__name__}, not a OneShotConfig")
        _check_version(folder, config.format_version)
        kwargs.pop("cli_overrides", None)
        try:
            return super().from_pretrained(folder, config=config, strict=strict, policy_folder=folder, **kwargs)
        except RuntimeError as exc:  # load_state_dict: the safetensors' demo trajectory has another shape
            if "size mismatch" not in str(exc):
                raise
            raise PolicyFolderError(f"{folder / SAFETENSORS_SINGLE_FILE} does not belong to {folder / TRACKED_POSES_FILE} "
                                    f"(different demonstration): {RELEARN}") from None

    def _save_pretrained(self, save_directory: Path) -> None:
        """config.json + model.safetensors (LeRobot), the skill files, and the processor pipelines: a whole folder."""
        if self.policy_folder is None:
            raise PolicyFolderError(f"{save_directory}: this OneShotPolicy has no skill files to save (it was built "
                                    "from a config alone): load one with OneShotPolicy.from_pretrained(FOLDER)")
        save_directory = Path(save_directory)
        super()._save_pretrained(save_directory)
        source = self.policy_folder
        if source.resolve() != save_directory.resolve():
            for name in folder_entries(source):
                src, dst = source / name, save_directory / name
                if src.is_dir():
                    shutil.rmtree(dst, ignore_errors=True)
                    shutil.copytree(src, dst)
                else:
                    shutil.copy2(src, dst)
        if not (save_directory / f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json").is_file():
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
        `observation.depth.<camera>` (mm) where the batch carries it.
        """
        state = batch[OBS_STATE]
        if state.ndim == 1:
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
                    depth = depth_to_uint16_mm(depths[b] if depths.ndim >= 3 else depths)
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


__all__ = ["OneShotPolicy", "PolicyFolderError", "check_policy_folder", "resolve_policy_folder",
           "image_to_hwc_uint8", "depth_to_uint16_mm"]
