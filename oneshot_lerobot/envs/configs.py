"""`OneShotScoopingEnv`: the twin's LeRobot `EnvConfig` (type "oneshot_scooping"), so `lerobot-eval` can run it.

    MUJOCO_GL=egl lerobot-eval --policy.path=policies/NAME --env.type=oneshot_scooping \
        --env.discover_packages_path=oneshot_lerobot --eval.n_episodes=4 --eval.batch_size=1 --output_dir=DIR

(`MUJOCO_GL=egl` on a headless machine: MuJoCo picks its renderer at import and this package sets no environment
variable; see `twin.rendering`.)

`--env.discover_packages_path=oneshot_lerobot` makes LeRobot import `oneshot_lerobot` and each of its top-level
subpackages, among them `oneshot_lerobot.envs` (this config, and the gym id) and `oneshot_lerobot.policies` (the
"oneshot" policy type). Importing this module registers the twin with gymnasium (`register_gym`), so the gym id
exists whenever the config class does; `package_name` names this package too, for LeRobot's fallback import.

`lerobot-eval` builds the env with `gym.make(gym_id, disable_env_checker=..., **gym_kwargs)`; gym.make takes
`max_episode_steps` itself (the TimeLimit wrapper that truncates at `episode_length`: the env never truncates), and
the rest reaches `ScoopingEnv.__init__`. Success reaches `lerobot-eval` through the vector env: its same-step
autoreset stores the last step's info, whose `is_success` the env computes, as `info["final_info"]`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from ..constants import (
    ACTION,
    ACTION_NAMES,
    CAMERA,
    CAMERA_HEIGHT,
    CAMERA_WIDTH,
    CONTROL_RATE,
    ENV_TYPE,
    GYM_ID,
    OBS_STATE,
    STATE_NAMES,
    image_key,
)
from ..twin.config import TwinConfig
from ..twin.env import (
    DEFAULT_MAX_EPISODE_STEPS,
    MAX_CAMERA_EVERY,
    MAX_CONTAINER_SHIFT,
    OBS_TYPES,
    register_gym,
)

MAX_EPISODE_LENGTH = 1800  # env steps: one minute at 30 Hz
MAX_TABLE_COORDINATE = 0.5  # m: container centres must lie on the table
TASK = "Scooping-v0"
PACKAGE = "oneshot_lerobot.envs"  # importing it registers GYM_ID
DEFAULT_CONTAINER_SHIFT = 0.05  # m: evaluation moves each container by up to 5 cm from the demonstrated place
DEFAULT_CAMERA_EVERY = 3  # env steps per camera frame: 10 Hz of a 30 Hz loop (rendering dominates a CPU step)

register_gym()


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class OneShotScoopingEnv(EnvConfig):
    """The scooping cell on the MuJoCo twin, the robot holding the scoop.

    Args:
        episode_length: env steps before the episode is truncated (30 per second).
        obs_type: "pixels_agent_pos" (state, Kinect RGB and depth) or "state" (the 20-D state only).
        container_shift: each container moves by up to this much (m, uniform per axis) at every reset.
        camera_every: the camera renders on every k-th step and repeats its last frame in between.
        n_balls: steel balls in the source container (None: the twin's default).
        source_xy, target_xy: the containers' nominal centres on the table (m; None: the twin's default), around
            which `container_shift` moves them, e.g. where they stood in the demonstration (`oneshot eval` does that
            from the policy folder; here say it: `--env.source_xy="[0.03,0.11]"`).
    """

    task: str | None = TASK
    fps: int = int(CONTROL_RATE)
    episode_length: int = DEFAULT_MAX_EPISODE_STEPS
    obs_type: str = "pixels_agent_pos"
    render_mode: str = "rgb_array"
    container_shift: float = DEFAULT_CONTAINER_SHIFT
    camera_every: int = DEFAULT_CAMERA_EVERY
    n_balls: int | None = None
    source_xy: list[float] | None = None
    target_xy: list[float] | None = None
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(ACTION_NAMES),))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            f"pixels/{CAMERA}": image_key(CAMERA),
        }
    )

    def __post_init__(self) -> None:
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"--env.obs_type={self.obs_type!r}: choose one of {', '.join(OBS_TYPES)}")
        if not 0.0 <= self.container_shift <= MAX_CONTAINER_SHIFT:
            raise ValueError(f"--env.container_shift={self.container_shift}: must be within [0, "
                             f"{MAX_CONTAINER_SHIFT}] m")
        if not 1 <= self.episode_length <= MAX_EPISODE_LENGTH:
            raise ValueError(f"--env.episode_length={self.episode_length}: must be within [1, "
                             f"{MAX_EPISODE_LENGTH}] steps (30 per second)")
        if not 1 <= self.camera_every <= MAX_CAMERA_EVERY:
            raise ValueError(f"--env.camera_every={self.camera_every}: must be within [1, {MAX_CAMERA_EVERY}] steps")
        if self.n_balls is not None and self.n_balls < 1:
            raise ValueError(f"--env.n_balls={self.n_balls}: must be at least 1 (or unset for the twin's default)")
        for name in ("source_xy", "target_xy"):
            xy = getattr(self, name)
            if xy is not None and (len(xy) != 2 or not all(abs(float(v)) <= MAX_TABLE_COORDINATE for v in xy)):
                raise ValueError(f"--env.{name}={xy}: give [x, y] in m, each within +-{MAX_TABLE_COORDINATE} m")
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(len(STATE_NAMES),))
        if self.obs_type == "pixels_agent_pos":
            self.features[f"pixels/{CAMERA}"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(CAMERA_HEIGHT, CAMERA_WIDTH, 3)
            )

    @property
    def package_name(self) -> str:
        return PACKAGE

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        kwargs: dict[str, Any] = {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "container_shift": self.container_shift,
            "camera_every": self.camera_every,
            "max_episode_steps": self.episode_length,  # taken by gym.make: the TimeLimit wrapper
        }
        if self.n_balls is not None or self.source_xy is not None or self.target_xy is not None:
            cfg = TwinConfig() if self.n_balls is None else TwinConfig(n_balls=self.n_balls)
            if self.source_xy is not None:
                cfg = cfg.replace(source=dataclasses.replace(cfg.source, position=tuple(map(float, self.source_xy))))
            if self.target_xy is not None:
                cfg = cfg.replace(target=dataclasses.replace(cfg.target, position=tuple(map(float, self.target_xy))))
            kwargs["cfg"] = cfg.validate()
        return kwargs
