"""`ScoopingEnv`: the twin as a gymnasium environment, the robot holding the scoop.

Action (float32, 13): the TCP target pose and the wrench target F_d of the impedance law, world frame:
  ACTION_NAMES = tcp.x tcp.y tcp.z (m), tcp.qw tcp.qx tcp.qy tcp.qz (unit quaternion, w first),
                 force.x force.y force.z (N), torque.x torque.y torque.z (N m).
One `step` lasts 1/fps s (30 Hz by default) of physics at 2 ms, the low-level loop (eq. 2 set-point, eq. 3 torques)
running every physics step.

Observation (dict, LeRobot's gym keys so `lerobot-eval` maps them):
  "agent_pos": float32 (20,) = STATE_NAMES: joint positions s0..w2 (rad), TCP pose (m, quaternion w first),
               wrist wrench in the sensor frame (N, N m);
  "pixels": {"kinect": uint8 (H, W, 3)} and "depth": {"kinect": uint16 (H, W), mm} when obs_type includes pixels.
Ground truth (masses, poses, contacts, phase) is only in `info["ground_truth"]`, never in the observation.
`info["metrics"]` holds the effort so far (mechanical work of the arm's joints, sum of |tau q_dot| dt, J) and the
episode time (s).

An episode terminates when the delivery has settled and the robot has finished: something delivered to the target,
no ball in flight, and the tool at rest (TCP slower than REST_SPEED / REST_ANGULAR_SPEED) and upright (the scoop
tilted less than UPRIGHT_MAX_TILT from level) for SETTLED_TIME: nothing can change after that. A pour that is held
tilted, or a tool still orienting back, does not end the episode (the policy's last skill reads its F/T payload
still, after orienting back); balls left in an upright scoop stay there. The env itself never truncates: gymnasium's
`TimeLimit` does, at the registered `max_episode_steps` (`gym.make(GYM_ID, max_episode_steps=N)`), or at the
`max_episode_steps` given to `make_env`. `info["is_success"]` is computed at every step from ground truth: at least
SUCCESS_MIN_TRANSFER in the target container and at most SUCCESS_MAX_SPILL spilled. At an episode's end the info
also carries `final_info` = {"is_success": ...}: in a vector env (what `lerobot-eval` runs: SyncVectorEnv with
same-step autoreset) gymnasium puts the last step's info there itself, and `make_env`'s `EpisodeLimit` wrapper does
the same for a single env.

When the camera renders (rendering is most of a step's cost on a CPU), the render policy says:
- "every" (the default, what gymnasium and `lerobot-eval` expect: pixels in every observation): `camera_every=k`
  renders on every k-th step only and repeats the last frame in between, as a camera slower than the control loop
  would;
- "on_request" (`set_render_policy("on_request")`): the caller says before `reset()`/`step()` whether the next
  observation needs fresh pixels (`request_frame()`, e.g. because the policy will look at it); otherwise the last
  frame is repeated (black before the first). Either way `frame_fresh` (and `info["frame_fresh"]`) says whether the
  observation's pixels were rendered for it.
`render()` returns the observation's RGB frame when that frame was rendered at the current state (one render for
both the policy and a video) and renders RGB alone otherwise.

Saved states (`get_state`/`set_state`, `TwinState`): MuJoCo's whole `MjData` (the integration state and the
quantities derived from it, which the observation reads as the last physics step left them) plus the Python state
of the env, its sim and its arm driver; restoring one and stepping on gives the same episode, bit for bit. A reset
keeps the settled bed of each (scene, container placement, bed seed) in a small per-process cache and restores it
the next time instead of dropping and settling the balls again (`bed_cache=False` settles every time).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from .. import constants
from ..constants import CAMERA, CONTROL_RATE, GYM_ID, JOINT_NAMES
from ..geometry import quat_to_matrix, rotation_angle, yaw_pitch_quat
from .config import TwinConfig
from .demonstrator import START_HEIGHT
from .state import TwinState, TwinStateError

# the robot I/O contract lives in constants.py; these names stay importable from here for existing importers
ACTION_NAMES = constants.ACTION_NAMES
STATE_NAMES = constants.STATE_NAMES
JOINT_STATE_NAMES = JOINT_NAMES
SUCCESS_MIN_TRANSFER = constants.SUCCESS_MIN_TRANSFER_KG  # kg in the target container
SUCCESS_MAX_SPILL = constants.SUCCESS_MAX_SPILL_KG  # kg outside every container
WORKSPACE_LOW = np.array([-0.5, -0.5, 0.0])  # m, TCP targets are clipped into this box above the table
WORKSPACE_HIGH = np.array([0.5, 0.5, 0.6])
MAX_FORCE = 60.0  # N, |F_d| per axis
MAX_TORQUE = 5.0  # N m
OBS_TYPES = ("state", "pixels_agent_pos")
DEFAULT_MAX_EPISODE_STEPS = constants.EPISODE_STEPS
SETTLED_TIME = 1.0  # s: a delivery counts as settled when the tool rests upright and no ball flies for this long
# (longer than any still hold of a skill: the unscoop weighs for 0.5 s and waits 0.6 s for a stalled pour)
REST_SPEED = 0.01  # m/s of the TCP below which the tool is at rest
REST_ANGULAR_SPEED = 0.05  # rad/s
UPRIGHT_MAX_TILT = 0.6  # rad between the scoop's z axis (out of the bowl) and the world's z: upright below this
MAX_CAMERA_EVERY = 30  # env steps between camera frames, at most (1 s at 30 Hz)
GRAMS_PER_KG = 1000.0
MAX_CONTAINER_SHIFT = 0.1  # m, per axis
RENDER_EVERY = "every"  # a fresh frame every camera_every steps (gymnasium's and lerobot-eval's expectation)
RENDER_ON_REQUEST = "on_request"  # a fresh frame only where request_frame() asked for one
RENDER_POLICIES = (RENDER_EVERY, RENDER_ON_REQUEST)
BED_CACHE_SIZE = 8  # settled beds kept per process (~1 MB each for 300 balls)
_BEDS: dict[tuple[str, int], TwinState] = {}


def start_pose(cfg: TwinConfig) -> tuple[np.ndarray, np.ndarray]:
    """Where the TCP waits at reset: behind the containers, level, like the demonstrator's start."""
    mid_y = 0.5 * (cfg.source.position[1] + cfg.target.position[1])
    return np.array([cfg.source.position[0] - 0.12, mid_y, START_HEIGHT]), yaw_pitch_quat(0.0, 0.0)


# poses the scooping task visits, used to pick an arm posture that reaches all of them (yaw 0: the scoop points
# along +x, as the cell is laid out); pitch is nose-down positive, heights over the containers' rims
TASK_DIG_PITCH = 0.6  # rad
TASK_SCOOPED_PITCH = -0.3  # rad
TASK_POUR_PITCH = 1.4  # rad
TASK_DIG_HEIGHT = 0.01  # m over the rim
TASK_CARRY_HEIGHT = 0.09  # m over the rim


def task_poses(cfg: TwinConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """Digging into the source, the scoop filled, and pouring over the target: where the arm must be able to go."""
    src, tgt = cfg.source, cfg.target
    rim = src.wall + src.inner_size[2]
    return [
        (np.array([src.position[0], src.position[1], rim + TASK_DIG_HEIGHT]), yaw_pitch_quat(0.0, TASK_DIG_PITCH)),
        (np.array([src.position[0], src.position[1], rim + TASK_DIG_HEIGHT]), yaw_pitch_quat(0.0, TASK_SCOOPED_PITCH)),
        (np.array([tgt.position[0], tgt.position[1], rim + TASK_CARRY_HEIGHT]), yaw_pitch_quat(0.0, TASK_POUR_PITCH)),
    ]


def action_from_pose(pos, quat, wrench=None) -> np.ndarray:
    """Pack a TCP target (and optional 6-D wrench target) into the env's action vector."""
    w = np.zeros(6) if wrench is None else np.asarray(wrench)
    return np.concatenate([np.asarray(pos), np.asarray(quat), w]).astype(np.float32)


class ScoopingEnv(gym.Env):
    """The scooping cell, the robot holding the scoop (module docstring: action, observation, info, episode end).

    Registered as GYM_ID (`register_gym`); `make_env` builds one with a step limit."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_RATE}

    def __init__(self, cfg: TwinConfig | None = None, *, obs_type: str = "pixels_agent_pos",
                 render_mode: str | None = "rgb_array", container_shift: float = 0.0, camera_every: int = 1,
                 render_policy: str = RENDER_EVERY, bed_cache: bool = True) -> None:
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type={obs_type!r}: choose one of {', '.join(OBS_TYPES)}")
        if not 0.0 <= container_shift <= MAX_CONTAINER_SHIFT:
            raise ValueError(f"container_shift={container_shift}: must be within [0, {MAX_CONTAINER_SHIFT}] m")
        if not 1 <= int(camera_every) <= MAX_CAMERA_EVERY:
            raise ValueError(f"camera_every={camera_every}: must be within [1, {MAX_CAMERA_EVERY}] steps")
        self.camera_every = int(camera_every)
        self.set_render_policy(render_policy)
        self.bed_cache = bool(bed_cache)
        self.beds_settled = 0  # resets that dropped and settled a bed (the others restored one)
        self._frame_requested = False
        self._frame_current = False  # the held frame shows the state as it is now
        self.frame_fresh = False
        self._frames = None
        self._effort = 0.0
        self._settled_steps = 0
        self._last_tcp = None  # (position, quaternion) after the last step: the TCP's speed
        self._start_time = 0.0
        base = (cfg or TwinConfig()).replace(operator="robot")
        self.base_cfg = base
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.container_shift = container_shift
        from .robot import ArmDriver
        from .sim import TwinSim

        self.sim = TwinSim(base, shared_model=True)
        self.arm = ArmDriver(self.sim)
        self._base_key = repr(self.sim.cfg)
        cam = base.camera
        state_space = spaces.Box(-np.inf, np.inf, (len(STATE_NAMES),), np.float32)
        obs = {"agent_pos": state_space}
        if obs_type == "pixels_agent_pos":
            obs["pixels"] = spaces.Dict({CAMERA: spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8)})
            obs["depth"] = spaces.Dict({CAMERA: spaces.Box(0, 65535, (cam.height, cam.width), np.uint16)})
        self.observation_space = spaces.Dict(obs)
        low = np.concatenate([WORKSPACE_LOW, -np.ones(4), -MAX_FORCE * np.ones(3), -MAX_TORQUE * np.ones(3)])
        high = np.concatenate([WORKSPACE_HIGH, np.ones(4), MAX_FORCE * np.ones(3), MAX_TORQUE * np.ones(3)])
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self._substep_index = 0
        self._steps = 0
        self._last_target_mass = 0.0

    # ------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        src = np.asarray(self.base_cfg.source.position) + rng.uniform(-1, 1, 2) * self.container_shift
        tgt = np.asarray(self.base_cfg.target.position) + rng.uniform(-1, 1, 2) * self.container_shift
        src = np.asarray(options.get("source_xy", src), dtype=float)
        tgt = np.asarray(options.get("target_xy", tgt), dtype=float)
        cfg = self.base_cfg.replace(
            source=dataclasses.replace(self.base_cfg.source, position=tuple(float(v) for v in src)),
            target=dataclasses.replace(self.base_cfg.target, position=tuple(float(v) for v in tgt)),
        ).validate()
        self.sim.cfg = cfg
        bed_seed = int(rng.integers(0, 2**31 - 1))
        self._reset_bed(cfg, bed_seed)
        self._substep_index = 0
        self._steps = 0
        self._last_target_mass = 0.0
        self._frames = None
        self._frame_current = False
        self._effort = 0.0
        self._settled_steps = 0
        self._last_tcp = None
        self._start_time = self.sim.time
        obs = self._observation()
        info = self._info()
        info["frame_fresh"] = self.frame_fresh
        return obs, info

    def _reset_bed(self, cfg: TwinConfig, bed_seed: int) -> None:
        """The arm at its start posture and the bed dropped and settled, or the same restored from the cache: a
        function of the placed config and the bed seed alone (the controller forgets its cached dynamics)."""
        key = (repr(cfg), bed_seed)
        saved = _BEDS.get(key) if self.bed_cache else None
        if saved is not None:
            self._restore_physics(saved)
            return
        pos, quat = start_pose(cfg)
        self.arm.plan_start(pos, quat, via=task_poses(cfg))
        self.sim.reset(bed_seed, hold=self.arm.hold)
        self.beds_settled += 1
        if self.bed_cache:
            while len(_BEDS) >= BED_CACHE_SIZE:
                _BEDS.pop(next(iter(_BEDS)))
            _BEDS[key] = self._physics_state()

    # ------------------------------------------------------------- render policy
    def set_render_policy(self, policy: str) -> None:
        """"every" (camera_every, the default) or "on_request" (fresh pixels only after `request_frame()`)."""
        if policy not in RENDER_POLICIES:
            raise ValueError(f"render_policy={policy!r}: choose one of {', '.join(RENDER_POLICIES)}")
        self.render_policy = policy

    def request_frame(self) -> None:
        """The next observation (of `reset` or `step`) carries freshly rendered pixels (policy "on_request")."""
        self._frame_requested = True

    def step(self, action):
        self._frame_current = False
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        self.arm.command(action[0:3], action[3:7], action[7:13])
        self.advance(1.0 / CONTROL_RATE)
        self._steps += 1
        masses = self.sim.masses()
        reward = (masses.target - self._last_target_mass) * GRAMS_PER_KG  # g delivered this step
        self._last_target_mass = masses.target
        success = masses.target >= SUCCESS_MIN_TRANSFER and masses.spilled <= SUCCESS_MAX_SPILL
        quiet = masses.in_flight == 0.0 and masses.target > 0.0 and self._tool_at_rest_upright()
        self._settled_steps = self._settled_steps + 1 if quiet else 0
        terminated = self._settled_steps * (1.0 / CONTROL_RATE) >= SETTLED_TIME
        info = self._info(masses)
        info["is_success"] = bool(success)
        obs = self._observation()
        info["frame_fresh"] = self.frame_fresh
        return obs, float(reward), terminated, False, info  # truncation: gymnasium's TimeLimit

    def _tool_at_rest_upright(self) -> bool:
        """The TCP moved less than REST_SPEED (and turned less than REST_ANGULAR_SPEED) over the last step and the
        scoop is upright."""
        pos, quat = self.sim.tcp_pose()
        last, self._last_tcp = self._last_tcp, (np.array(pos, dtype=float), np.array(quat, dtype=float))
        if last is None:
            return False
        speed = float(np.linalg.norm(self._last_tcp[0] - last[0])) * CONTROL_RATE
        turn = rotation_angle(self._last_tcp[1], last[1]) * CONTROL_RATE
        upright = float(quat_to_matrix(self._last_tcp[1])[2, 2]) >= math.cos(UPRIGHT_MAX_TILT)
        return speed < REST_SPEED and turn < REST_ANGULAR_SPEED and upright

    def advance(self, duration: float) -> int:
        """Run physics for `duration` s with the arm's loop every step; returns the number of steps."""
        import mujoco

        sim = self.sim
        dt = sim.dt
        start = self._substep_index
        stop = int(round((start * dt + duration) / dt))
        model, data, arm = sim.model, sim.data, self.arm
        ctrl, qvel = arm.torque_slice, sim.index.arm_dof
        self._frame_current = False
        work = 0.0
        for _ in range(stop - start):
            arm.physics_step()
            mujoco.mj_step(model, data)
            work += float(np.abs(data.ctrl[ctrl] * data.qvel[qvel]).sum())
        self._effort += work * dt
        self._substep_index = stop
        return stop - start

    def render(self):
        """The camera's RGB frame of the current state: the observation's own frame when it was rendered at this
        state (no second render), a fresh RGB render otherwise."""
        if self._frame_current and self._frames is not None:
            return self._frames[0]
        return self.sim.render_rgb()

    # ------------------------------------------------------------- saved states
    def get_state(self) -> TwinState:
        """Everything that decides what this env does from now on (see the module doc), as a `TwinState`."""
        env = {name: getattr(self, name) for name in ENV_STATE_FIELDS}
        if self._frames is not None:
            env["_frames"] = tuple(f.copy() for f in self._frames)
        return dataclasses.replace(self._physics_state(), env=env)

    def _physics_state(self) -> TwinState:
        """MuJoCo's data, the placed config, the phase and the arm driver: what a settled bed is."""
        import copy

        return TwinState(base_key=self._base_key, data=copy.copy(self.sim.data), cfg=self.sim.cfg,
                         phase=self.sim.phase, arm=self.arm.get_state(), env={})

    def set_state(self, state: TwinState) -> None:
        """Put the env back where `get_state` found it (a state of the same scene: ball count, camera, ...)."""
        self._restore_physics(state)
        for name in ENV_STATE_FIELDS:
            value = state.env[name]
            setattr(self, name, tuple(f.copy() for f in value) if name == "_frames" and value is not None else value)
        self._frame_requested = False

    def _restore_physics(self, state: TwinState) -> None:
        import mujoco

        if state.base_key != self._base_key:
            raise TwinStateError("the saved twin state belongs to another scene (ball count, camera or physics "
                                 "differ): restore it into an env built from the config it was saved from")
        mujoco.mj_copyData(self.sim.data, self.sim.model, state.data)
        self.sim.cfg = state.cfg
        self.sim.phase = state.phase
        self.arm.set_state(state.arm)

    def close(self):
        self.sim.close()

    # ------------------------------------------------------------- helpers
    def state_vector(self) -> np.ndarray:
        q, _, _ = self.sim.joint_state()
        pos, quat = self.sim.tcp_pose()
        return np.concatenate([q, pos, quat, self.sim.wrench()]).astype(np.float32)

    def current_observation(self) -> dict:
        """The observation of the current state without rendering (the held frame): what a run restored from a saved
        state continues from, the same observation the step before the save returned."""
        obs = {"agent_pos": self.state_vector()}
        if self.obs_type == "pixels_agent_pos" and self._frames is not None:
            obs["pixels"] = {CAMERA: self._frames[0]}
            obs["depth"] = {CAMERA: self._frames[1]}
        return obs

    def _observation(self) -> dict:
        obs = {"agent_pos": self.state_vector()}
        requested, self._frame_requested = self._frame_requested, False
        self.frame_fresh = False
        if self.obs_type == "pixels_agent_pos":
            if self.render_policy == RENDER_EVERY:
                fresh = self._frames is None or self._steps % self.camera_every == 0
            else:
                fresh = requested
            if fresh:
                self._frames = self.sim.render_rgbd()
                self._frame_current = self.frame_fresh = True
            elif self._frames is None:  # on request, nothing asked for yet: a black frame, flagged stale
                cam = self.sim.cfg.camera
                self._frames = (np.zeros((cam.height, cam.width, 3), np.uint8),
                                np.zeros((cam.height, cam.width), np.uint16))
            rgb, depth = self._frames
            obs["pixels"] = {CAMERA: rgb}
            obs["depth"] = {CAMERA: depth}
        return obs

    def _info(self, masses=None) -> dict:
        gt = self.sim.ground_truth()
        if masses is not None:
            gt["mass"] = masses.as_dict()
        metrics = {"effort_j": self._effort, "time_s": self.sim.time - self._start_time}
        return {"ground_truth": gt, "metrics": metrics, "is_success": False}


# the env's own Python state that a saved state carries (besides MuJoCo's data, the sim's and the arm's)
ENV_STATE_FIELDS = ("_substep_index", "_steps", "_last_target_mass", "_frames", "_frame_current", "frame_fresh",
                    "_effort", "_settled_steps", "_last_tcp", "_start_time")


class EpisodeLimit(TimeLimit):
    """Gymnasium's `TimeLimit` as `make_env` wraps the env: truncates at `max_episode_steps` (never on the step that
    also terminates), puts the last step's `is_success` into `info["final_info"]` as a vector env's autoreset does,
    and lets attribute reads through to the env (`env.sim`, `env.arm`), as callers of `make_env` expect."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        truncated = bool(truncated and not terminated)
        if terminated or truncated:
            info["final_info"] = {"is_success": bool(info.get("is_success", False))}
        return obs, reward, terminated, truncated, info

    def set_state(self, state: TwinState) -> None:
        """`ScoopingEnv.set_state`, and the step limit counted from the saved episode's start."""
        self.env.set_state(state)
        self._elapsed_steps = self.env._steps

    def __getattr__(self, name: str):
        if name.startswith("__") or name == "env":  # copy/pickle probes, and no recursion before __init__ ran
            raise AttributeError(name)
        return getattr(self.env, name)


def make_env(cfg: TwinConfig | None = None, *, max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
             **kwargs) -> EpisodeLimit:
    """A ready `ScoopingEnv` (keyword arguments as its constructor's) inside `EpisodeLimit(max_episode_steps)`."""
    if int(max_episode_steps) < 1:
        raise ValueError(f"max_episode_steps={max_episode_steps}: must be at least 1")
    return EpisodeLimit(ScoopingEnv(cfg, **kwargs), max_episode_steps=int(max_episode_steps))


def register_gym() -> None:
    """Register the twin with gymnasium under GYM_ID (idempotent); `gym.make(GYM_ID, max_episode_steps=N)` overrides
    the default step limit of gymnasium's TimeLimit."""
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point="oneshot_lerobot.twin.env:ScoopingEnv",
                     max_episode_steps=DEFAULT_MAX_EPISODE_STEPS)
