"""Rollouts: each planned episode on a fresh twin with a fresh policy, as jobs of the one runner (`parallel.py`:
local processes or Ray).

Why fresh per episode: an episode's result must be a function of its plan (seed, ball count) and the policy folder
alone, never of which episodes ran before it in the same process, so that 1 worker and 4 workers give the same
numbers. Building the env (~1-3 s) and loading the policy (~1 s) are small beside a rollout of hundreds of steps.
Threads of torch and OpenCV are pinned to one per process for the same reason (and because the workers already
fill the cores).

The policy is driven exactly as `lerobot-eval` drives one: `preprocess_observation(obs)` (pixels -> float images
channels-first, agent_pos -> observation.state), plus the depth map as `observation.depth.kinect`, the policy's
preprocessor, `select_action`, its postprocessor, `.numpy()[0]` -> `env.step`; on the steps a OneShotPolicy says
it will not look at the camera the frames are left out of the batch (`PolicyAdapter.looks_at_pixels`), which changes
no action and saves converting them. Anything with `reset()` and
`select_action(batch)` can be evaluated (`PolicyAdapter`); a policy with a skill runtime also reports the active
skill per step and, at the end, its per-skill outcomes and F/T mass estimates.

The camera renders once per state: a video frame reuses the observation's RGB frame when the env rendered it at
that state (`ScoopingEnv.render`), and renders RGB alone only on the steps between camera frames; the frames are
the same pixels either way. A worker's settled beds are kept (`twin.env`), which pays off where episodes share a
seed (trials, `evaluation/trials.py`); `EvalSetup.reuse_frames=False, bed_cache=False` is the old cost, kept for
`benchmarks/episode_cost.py`.

A worker writes its episode (the one-episode rollout dataset and the video) into a temporary folder of its own and
returns the files as bytes with the metrics: the driver unpacks them into its staging folder. Nothing assumes the
driver's folders are visible to the worker (a Ray worker may run on another node).
"""

from __future__ import annotations

import io
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import CAMERA, CONTROL_RATE, depth_key
from ..dataset_io.writing import quiet_libraries
from ..errors import OneShotError
from ..parallel import RunnerConfig, pack_folder, run_jobs, unpacked
from .metrics import EpisodeMetrics, EpisodePlan, MetricsTracker
from .rollout_dataset import NO_SKILL, RolloutWriter
from .suite import EvalSuite
from .video import EpisodeVideo, video_name

# a worker renders off-screen and runs single-threaded (identical arithmetic whatever the worker count); whether the
# hub is reachable is the caller's decision (the CLI's), which spawned workers inherit with the environment
WORKER_ENV = {"MUJOCO_GL": "egl", "SVT_LOG": "1", "OMP_NUM_THREADS": "1"}
PART_DIR = "part"  # inside an episode's file bundle: its one-episode rollout dataset


class EvalError(OneShotError, ValueError):
    """Bad input to `oneshot eval` (not a policy folder, a bad mode, an impossible setting): one line."""


PIXEL_KEYS = ("pixels", "depth")  # the observation's camera entries (the twin's RGB and depth)


class PolicyAdapter:
    """Drives any policy with `reset()` and `select_action(batch)` the way `lerobot-eval` does, plus depth."""

    def __init__(self, policy: Any, preprocessor: Callable | None = None, postprocessor: Callable | None = None,
                 *, pass_depth: bool = True) -> None:
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.pass_depth = pass_depth

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: dict) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation

        if not self.looks_at_pixels():
            obs = {k: v for k, v in obs.items() if k not in PIXEL_KEYS}
        batch = preprocess_observation(obs)
        if self.pass_depth and "depth" in obs and CAMERA in obs["depth"]:
            batch[depth_key(CAMERA)] = torch.from_numpy(np.ascontiguousarray(obs["depth"][CAMERA]))[None]
        batch["task"] = [""]  # what lerobot-eval adds for an env without a language instruction
        if self.preprocessor is not None:
            batch = self.preprocessor(batch)
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        if self.postprocessor is not None:
            action = self.postprocessor(action)
        if hasattr(action, "to"):
            action = action.to("cpu").numpy()
        action = np.asarray(action, dtype=np.float32)
        return action[0] if action.ndim == 2 else action

    def looks_at_pixels(self) -> bool:
        """Whether the policy will read this step's camera frames. A policy whose runtimes all say they will not
        (OneShotPolicy's runtimes: `needs_image`, true on the first frames and while visual servoing) gets the
        observation without them, so the frames it ignores are not turned into float images (LeRobot's
        `preprocess_observation`: about 11 ms for a 640x480 frame, a tenth of an eval episode) and its action is
        the same; any other policy gets every frame, as `lerobot-eval` gives it."""
        runtimes = getattr(self.policy, "runtimes", None)
        if not isinstance(runtimes, list) or not runtimes:
            return True
        return any(getattr(rt, "needs_image", True) for rt in runtimes)

    def runtime(self) -> Any | None:
        """The policy's skill runtime, if it has one (`policy.runtime` or the first of `policy.runtimes`)."""
        rt = getattr(self.policy, "runtime", None)
        if rt is None:
            rts = getattr(self.policy, "runtimes", None)
            if rts:
                rt = rts[0] if isinstance(rts, (list, tuple)) else next(iter(rts.values()), None) \
                    if isinstance(rts, dict) else None
        return rt

    def active_skill(self) -> str | None:
        rt = self.runtime()
        name = getattr(rt, "active_skill", None) if rt is not None else None
        return name() if callable(name) else name

    def report(self) -> dict | None:
        rt = self.runtime()
        if rt is not None and hasattr(rt, "report"):
            return rt.report()
        return None


def load_oneshot_policy(path: str, mode: str | None = None) -> PolicyAdapter:
    """`OneShotPolicy.from_pretrained(path)` with its saved pre/post processors, `mode` overriding the config's."""
    import contextlib

    from ..policies.oneshot.modeling_oneshot import OneShotPolicy  # noqa: F401 - registers the "oneshot" type

    kwargs = {}
    if mode is not None:
        from lerobot.configs.policies import PreTrainedConfig

        config = PreTrainedConfig.from_pretrained(path)
        config.mode = mode
        kwargs["config"] = config
    with contextlib.redirect_stdout(io.StringIO()):  # LeRobot prints "Loading weights from local directory"
        policy = OneShotPolicy.from_pretrained(path, **kwargs)
    policy.eval()
    pre, post = _processors(policy, path)
    return PolicyAdapter(policy, pre, post)


def _processors(policy, path: str):
    """The saved pipelines (as lerobot-eval loads them, on the CPU); the policy's defaults where none were saved."""
    from lerobot.policies.factory import make_pre_post_processors

    overrides = {"device_processor": {"device": "cpu"}, "rename_observations_processor": {"rename_map": {}}}
    from ..policies.oneshot.policy_folder import has_preprocessor

    if has_preprocessor(Path(path)):
        return make_pre_post_processors(policy.config, pretrained_path=path, preprocessor_overrides=overrides)
    from ..policies.oneshot.processor_oneshot import make_oneshot_pre_post_processors

    return make_oneshot_pre_post_processors(policy.config)


@dataclass(frozen=True)
class EvalSetup:
    """Everything a worker needs, picklable: the nominal twin, the suite, how to build the policy, where to write."""

    twin_cfg: Any  # TwinConfig with the demo's container positions and camera
    suite: EvalSuite
    policy_factory: Callable[[], PolicyAdapter]
    skill_vocab: tuple[str, ...]
    repo_id: str
    task: str
    vcodec: str = "libsvtav1"
    fps: int = int(CONTROL_RATE)
    rollouts: bool = True  # write every frame into the rollout dataset (off: metrics only, for benchmarks)
    # the cost switches (results are the same either way; `benchmarks/episode_cost.py` measures both):
    reuse_frames: bool = True  # a video frame is the observation's own when that was rendered at the same state
    camera_rate_video: bool = True  # the video shows the camera's frames at its rate (no renders of its own)
    bed_cache: bool = True  # settled beds restored from the worker's cache (a hit needs the same seed and balls)


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run: its plan and the evaluation's setup (a job of the runner)."""

    plan: EpisodePlan
    setup: EvalSetup


@dataclass
class EpisodeOutcome:
    metrics: EpisodeMetrics
    bundle: bytes | None  # tar of the episode's files: `part/` (its one-episode dataset) and its video, if any
    video: str | None  # the video's file name inside the bundle
    histogram: Any  # the episode's depth histogram (exact depth statistics of the merged dataset)
    image_stats: Any  # the episode's RGB statistics (dataset_io.writing.ImageStats)
    frames: int
    unknown_skills: list[str] = field(default_factory=list)
    renders: int = 0  # camera frames the twin rendered for this episode (policy and video together)

    def unpack(self, parts_dir: Path, videos_dir: Path) -> tuple[Path | None, Path | None]:
        """Write the bundle's files where the driver keeps them: (the part's folder, the video's path)."""
        part = video = None
        if self.bundle is None:
            return part, video
        with unpacked(self.bundle, parts_dir) as tmp:
            if (tmp / PART_DIR).is_dir():
                part = parts_dir / f"episode_{self.metrics.index:05d}"
                (tmp / PART_DIR).rename(part)
            if self.video:
                video = videos_dir / self.video
                (tmp / self.video).rename(video)
        return part, video


def describe_job(job: EpisodeJob) -> str:
    return f"episode {job.plan.index} (seed {job.plan.seed}, {job.plan.n_balls} balls)"


def run_episode_job(job: EpisodeJob) -> EpisodeOutcome:
    """The runner's job function: the episode in a temporary folder of the worker's, its files returned as bytes."""
    scratch = Path(tempfile.mkdtemp(prefix="oneshot-episode-"))
    try:
        outcome = run_episode(job.plan, job.setup, scratch)
        outcome.bundle = pack_folder(scratch)
        return outcome
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_episode(plan: EpisodePlan, setup: EvalSetup, scratch: Path) -> EpisodeOutcome:
    """One episode: fresh env and policy, every frame into its own one-episode dataset under `scratch`, optionally
    filmed there too."""
    from ..twin.env import make_env

    t0 = time.perf_counter()
    suite = setup.suite
    adapter = setup.policy_factory()
    _pin_threads()
    env = make_env(setup.twin_cfg.replace(n_balls=plan.n_balls), obs_type="pixels_agent_pos",
                   container_shift=suite.container_shift_m, max_episode_steps=suite.max_episode_steps,
                   camera_every=suite.camera_every, bed_cache=setup.bed_cache)
    # the policy sees what lerobot-eval shows it (a frame every camera_every steps, held between). The video shows
    # the camera's own frames at the camera's rate (camera_rate_video: no render of its own); otherwise a frame of
    # every step: the observation's own where it is fresh, an RGB render of its own between
    film = env.render if setup.reuse_frames else env.unwrapped.sim.render_rgb
    camera_video = setup.camera_rate_video and setup.reuse_frames
    writer = None
    video_fps = setup.fps / suite.camera_every if camera_video else setup.fps
    video = EpisodeVideo(scratch / video_name(plan.index), fps=video_fps) if plan.video else None

    def film_step(observation: dict) -> None:
        if video is None:
            return
        if not camera_video:
            video.add(film())
        elif env.unwrapped.frame_fresh:
            video.add(observation["pixels"][CAMERA])

    vocab = {name: i for i, name in enumerate(setup.skill_vocab)}
    unknown: set[str] = set()
    try:
        obs, info = env.reset(seed=plan.seed)
        adapter.reset()
        cam = env.sim.cfg.camera
        if setup.rollouts:
            writer = RolloutWriter(scratch / PART_DIR, setup.repo_id, setup.fps, cam.height, cam.width,
                                   task=setup.task, vcodec=setup.vcodec)
        tracker = MetricsTracker(plan, setup.twin_cfg.source.position, setup.twin_cfg.target.position, env.sim.cfg,
                                 info)
        film_step(obs)
        while True:
            action = adapter.act(obs)
            skill = adapter.active_skill()
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = bool(terminated or truncated)
            if skill is not None and skill not in vocab:
                unknown.add(skill)
            if writer is not None:
                writer.add(obs, action, reward, done, bool(info.get("is_success", False)),
                           vocab.get(skill, NO_SKILL) if skill is not None else NO_SKILL)
            tracker.step(reward, terminated, truncated, info)
            film_step(next_obs)
            obs = next_obs
            if done:
                break
        if writer is not None:
            writer.save_episode()
            writer.finalize()
        metrics = tracker.finish(adapter.report(), setup.fps)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        if video is not None:
            video.close()
        env.close()
    metrics.wall_s = time.perf_counter() - t0
    return EpisodeOutcome(metrics, None, video.path.name if video else None,
                          writer.histogram if writer is not None else None,
                          writer.image_stats if writer is not None else None, metrics.steps, sorted(unknown),
                          renders=env.unwrapped.sim.renders)


def _pin_threads() -> None:
    """One thread per process for torch and OpenCV: identical arithmetic whatever the worker count."""
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(1)
    if "cv2" in sys.modules:
        import cv2

        cv2.setNumThreads(1)


def _worker_init() -> None:
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    quiet_libraries()


def run_episodes(plans: Sequence[EpisodePlan], setup: EvalSetup, *, runner: RunnerConfig | None = None,
                 progress: bool = True,
                 on_result: Callable[[int, EpisodeOutcome], None] | None = None) -> list[EpisodeOutcome]:
    """All episodes, in episode order, on the runner's backend (default: this process); `on_result` sees each
    outcome as it arrives (the evaluator unpacks its files there)."""
    jobs = [EpisodeJob(plan, setup) for plan in plans]

    def successes(done: list[EpisodeOutcome]) -> str:
        return f"success {sum(o.metrics.success for o in done)}/{len(done)}"

    return run_jobs(run_episode_job, jobs, runner, describe=describe_job, init=_worker_init, progress=progress,
                    desc="eval episodes", unit="ep", postfix=successes, on_result=on_result)


def plan_episodes(suite: EvalSuite, videos: int) -> list[EpisodePlan]:
    """Episode i: seed suite.seed + i, its ball count from that seed alone, filmed if i < videos."""
    return [EpisodePlan(i, seed, suite.ball_count_for(seed), video=i < videos)
            for i, seed in enumerate(suite.episode_seeds())]


def cleanup(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
