"""Pre- and post-processor pipelines of the one-shot policy (LeRobot's `make_<type>_pre_post_processors`).

Nothing is normalized (the skill runtime works in SI units), so the pipelines only rename, batch and place
tensors, plus one step of our own: depth. `lerobot-eval`'s `preprocess_observation` forwards only `pixels`
(uint8 images), `agent_pos` and `environment_state` from an env, so a uint16 depth map can reach a policy only
packed into an RGB image; `OneShotDepthUnpackProcessorStep` turns such an image back into exact millimetres.

Packing (lossless, 0..65535 mm; the codec the datasets store depth with, `bags/depth.py`): an image
`pixels/<camera>_depth` of uint8 (H, W, 3) with
  R = mm >> 8, G = mm & 0xFF, B = min(mm >> 4, 255) (a preview, ignored when unpacking).
After `preprocess_observation` it is `observation.images.<camera>_depth`, float32 (B, 3, H, W) = byte / 255; the
step rounds it back (mm = 256 * round(255 * R) + round(255 * G)) and writes `observation.depth.<camera>` (int32 mm,
(B, H, W)), removing the packed image.

`lerobot-eval` overrides the steps named `device_processor` and `rename_observations_processor` of a saved
preprocessor: both are present.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
)
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

from ...bags.depth import BYTE_LEVELS, BYTE_MAX, HI, LO, pack_depth
from .configuration_oneshot import DEFAULT_CAMERA, OneShotConfig, depth_key, image_key

DEPTH_UNPACK_STEP = "oneshot_depth_unpack_processor"
PACKED_DEPTH_SUFFIX = "_depth"  # camera "kinect" -> packed image "kinect_depth"


def packed_depth_camera(camera: str) -> str:
    """The camera name under which an env publishes `camera`'s depth packed into RGB."""
    return camera + PACKED_DEPTH_SUFFIX


#: uint16 depth (H, W) in mm -> uint8 (H, W, 3), as an env publishes it for `lerobot-eval`: the datasets' codec
pack_depth_rgb = pack_depth


def unpack_depth_rgb(packed: torch.Tensor) -> torch.Tensor:
    """Packed depth as `preprocess_observation` gives it, float (..., 3, H, W) in [0, 1] -> int32 mm (..., H, W);
    on the tensor's device, batched (`bags.depth.depth_to_mm` is the numpy one-frame form of the same formula)."""
    hi = torch.round(packed[..., HI, :, :] * BYTE_MAX).to(torch.int32)
    lo = torch.round(packed[..., LO, :, :] * BYTE_MAX).to(torch.int32)
    return hi * BYTE_LEVELS + lo


@dataclass
@ProcessorStepRegistry.register(name=DEPTH_UNPACK_STEP)
class OneShotDepthUnpackProcessorStep(ObservationProcessorStep):
    """`observation.images.<camera>_depth` (packed RGB) -> `observation.depth.<camera>` (int32 mm); a no-op if absent."""

    camera: str = DEFAULT_CAMERA

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        packed = observation.pop(image_key(packed_depth_camera(self.camera)), None)
        if packed is not None and depth_key(self.camera) not in observation:
            observation[depth_key(self.camera)] = unpack_depth_rgb(packed)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"camera": self.camera}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        """The packed image leaves the features (depth is a side channel of the runtime, not a declared input)."""
        out = features.copy()
        obs = dict(features.get(PipelineFeatureType.OBSERVATION, {}))
        obs.pop(image_key(packed_depth_camera(self.camera)), None)
        out[PipelineFeatureType.OBSERVATION] = obs
        return out


def make_oneshot_pre_post_processors(
    config: OneShotConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The pipelines `lerobot-eval` and `OneShotPolicy` use; `dataset_stats` is accepted and unused (no normalization)."""
    del dataset_stats
    input_steps = [
        RenameObservationsProcessorStep(rename_map={}),
        OneShotDepthUnpackProcessorStep(camera=config.camera),
        AddBatchDimensionProcessorStep(),
        DeviceProcessorStep(device=config.device or "cpu"),
    ]
    output_steps = [DeviceProcessorStep(device="cpu")]
    return (
        PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](
            steps=input_steps,
            name=POLICY_PREPROCESSOR_DEFAULT_NAME,
        ),
        PolicyProcessorPipeline[PolicyAction, PolicyAction](
            steps=output_steps,
            name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
            to_transition=policy_action_to_transition,
            to_output=transition_to_policy_action,
        ),
    )
