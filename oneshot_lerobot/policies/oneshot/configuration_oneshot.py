"""`OneShotConfig`: the LeRobot configuration of the one-shot skill policy (type "oneshot").

The policy is not a network: its "weights" are the skill files `oneshot learn` writes beside `config.json`
(skill sequence, object database, camera model, tracked poses, Q-tables). The config therefore holds only what
chooses how those files are executed (`mode`, `camera`, gain overrides) and the feature contract with the twin,
so that `lerobot-eval --policy.path=...` and `make_policy` can build it like any other LeRobot policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim.optimizers import AdamWConfig

from ...constants import (
    ACTION,
    ACTION_DIM,
    ACTION_NAMES,
    CAMERA,
    CAMERA_HEIGHT,
    CAMERA_WIDTH,
    OBS_STATE,
    POLICY_MODES,
    POLICY_TYPE,
    STATE_DIM,
    STATE_NAMES,
    depth_key,
    image_key,
)
from .policy_folder import FORMAT_VERSION

MODES = POLICY_MODES  # the skill runtime (paper section III), or the open-loop replay baseline
DEFAULT_CAMERA = CAMERA
KINECT_SHAPE_CHW = (3, CAMERA_HEIGHT, CAMERA_WIDTH)  # the Kinect's RGB stream as LeRobot hands it to a policy
__all__ = ["ACTION_DIM", "DEFAULT_CAMERA", "FORMAT_VERSION", "KINECT_SHAPE_CHW", "MODES", "POLICY_TYPE", "STATE_DIM",
           "OneShotConfig", "depth_key", "image_key"]


def _default_inputs() -> dict[str, PolicyFeature]:
    return {
        OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
        image_key(DEFAULT_CAMERA): PolicyFeature(type=FeatureType.VISUAL, shape=KINECT_SHAPE_CHW),
    }


def _default_outputs() -> dict[str, PolicyFeature]:
    return {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}


@PreTrainedConfig.register_subclass(POLICY_TYPE)
@dataclass
class OneShotConfig(PreTrainedConfig):
    """How a learned skill sequence is executed on the robot (or the twin).

    Args:
        mode: "skills" runs the skill runtime (perceive, then each skill's control law towards its goal state);
            "replay" replays the demonstrated tool trajectory open loop (the baseline the paper improves on).
        camera: name of the RGB-D camera the runtime perceives with; its stream is `observation.images.<camera>`
            (and `observation.depth.<camera>` where the caller has depth).
        format_version: version of the policy folder's layout; only FORMAT_VERSION loads.
        skill_gains: overrides of the runtime's named gains (name -> value, units as the runtime documents them).
    """

    mode: str = "skills"
    camera: str = DEFAULT_CAMERA
    format_version: int = FORMAT_VERSION
    skill_gains: dict[str, float] = field(default_factory=dict)

    n_obs_steps: int = 1
    input_features: dict[str, PolicyFeature] | None = field(default_factory=_default_inputs)
    output_features: dict[str, PolicyFeature] | None = field(default_factory=_default_outputs)
    # Nothing is normalized: the runtime works in SI units on the raw state, and images in [0, 1].
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.IDENTITY,
            "VISUAL": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in MODES:
            raise ValueError(f"OneShotConfig.mode={self.mode!r}: choose one of {', '.join(MODES)}")
        if not self.camera or "/" in self.camera or "." in self.camera:
            raise ValueError(f"OneShotConfig.camera={self.camera!r}: a camera name such as {DEFAULT_CAMERA!r}")
        bad = {k: v for k, v in self.skill_gains.items() if not isinstance(v, (int, float))}
        if bad:
            raise ValueError(f"OneShotConfig.skill_gains: values must be numbers, got {bad}")

    @property
    def image_key(self) -> str:
        return image_key(self.camera)

    @property
    def depth_key(self) -> str:
        return depth_key(self.camera)

    # ------------------------------------------------------------ what PreTrainedConfig requires
    def get_optimizer_preset(self) -> AdamWConfig:
        """A preset only because LeRobot asks for one: the policy has no trainable parameters (lr 0)."""
        return AdamWConfig(lr=0.0, weight_decay=0.0)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """The state and action vectors must be the twin's (20 and 13 named values); the camera must be an input."""
        inputs = self.input_features or {}
        outputs = self.output_features or {}
        state = inputs.get(OBS_STATE)
        if state is None or tuple(state.shape) != (STATE_DIM,):
            raise ValueError(f"oneshot policy: input {OBS_STATE} must have shape ({STATE_DIM},) "
                             f"({', '.join(STATE_NAMES)}); got {None if state is None else tuple(state.shape)}")
        image = inputs.get(self.image_key)
        if image is None or image.type is not FeatureType.VISUAL:
            raise ValueError(f"oneshot policy: input {self.image_key} (VISUAL) is missing; inputs are {sorted(inputs)}")
        action = outputs.get(ACTION)
        if action is None or tuple(action.shape) != (ACTION_DIM,):
            raise ValueError(f"oneshot policy: output {ACTION} must have shape ({ACTION_DIM},) "
                             f"({', '.join(ACTION_NAMES)}); got {None if action is None else tuple(action.shape)}")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
